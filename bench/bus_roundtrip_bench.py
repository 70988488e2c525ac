"""Bus benchmark: C++ -> Python -> C++ (the daemon's Bus) next to Python -> Python -> Python.

Both ends echo through the same Python peer (python -m arcloop.bus.echo) over loopback
TCP; the figures: publish rate, echo rate and round-trip latency p50/p99 (one message in
flight). Usage: python bench/bus_roundtrip_bench.py [--build build]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def python_baseline(rtt_count: int, rate_count: int, payload_size: int) -> dict:
    import zenoh

    sys.path.insert(0, str(REPO / "python" / "supervisor"))
    from arcloop.bus.session import zenoh_config
    from arcloop.config.cell import ZenohConfig
    from arcloop.util.netutil import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = zenoh.open(zenoh_config(ZenohConfig(listen=[endpoint])))
    cond = threading.Condition()
    received = [0]
    sub = session.declare_subscriber("arcloop/bench/pong", zenoh.handlers.FifoChannel(65536))

    def recv_loop() -> None:
        try:
            while True:
                sub.handler.recv()
                with cond:
                    received[0] += 1
                    cond.notify_all()
        except zenoh.ZError:
            pass

    t = threading.Thread(target=recv_loop, daemon=True)
    t.start()
    pub = session.declare_publisher("arcloop/bench/ping", congestion_control=zenoh.CongestionControl.BLOCK)
    echo = subprocess.Popen([sys.executable, "-m", "arcloop.bus.echo", "--connect", endpoint, "--in",
                             "arcloop/bench/ping", "--out", "arcloop/bench/pong"], stdout=subprocess.PIPE,
                            stdin=subprocess.PIPE, text=True)
    try:
        assert echo.stdout.readline().strip() == "ready"
        payload = b"x" * payload_size

        def wait_for(n: int, timeout: float) -> bool:
            with cond:
                return cond.wait_for(lambda: received[0] >= n, timeout)

        for _ in range(400):
            pub.put(payload)
            if wait_for(1, 0.05):
                break
        wait_for(10**9, 0.3)
        rtts = []
        for _ in range(rtt_count):
            with cond:
                target = received[0] + 1
            t0 = time.perf_counter()
            pub.put(payload)
            assert wait_for(target, 5.0)
            rtts.append((time.perf_counter() - t0) * 1e6)
        rtts.sort()
        with cond:
            before = received[0]
        t0 = time.perf_counter()
        for _ in range(rate_count):
            pub.put(payload)
        put_s = time.perf_counter() - t0
        wait_for(before + rate_count, 60.0)
        echo_s = time.perf_counter() - t0
        got = received[0] - before
        return {"impl": "python", "payload_bytes": payload_size, "rtt_p50_us": statistics.median(rtts),
                "rtt_p99_us": rtts[min(len(rtts) - 1, len(rtts) * 99 // 100)],
                "publish_rate_hz": rate_count / put_s, "echo_rate_hz": got / echo_s, "echoed": got,
                "sent": rate_count}
    finally:
        echo.terminate()
        echo.wait(5)
        sub.undeclare()
        t.join(2)
        pub.undeclare()
        session.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", default=str(REPO / "build"))
    ap.add_argument("--rtt", type=int, default=2000)
    ap.add_argument("--rate", type=int, default=20000)
    ap.add_argument("--payload", type=int, default=64)
    args = ap.parse_args()
    out = subprocess.run([str(Path(args.build) / "bus_roundtrip_bench"), str(args.rtt), str(args.rate),
                          str(args.payload)], capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        print(out.stderr, file=sys.stderr)
        return 1
    cpp = json.loads(out.stdout.strip().splitlines()[-1])
    py = python_baseline(args.rtt, args.rate, args.payload)
    print(f"Zenoh round trip over loopback, {args.payload}-byte payload, {args.rtt} round trips, "
          f"{args.rate} messages for the rates")
    print(f"{'':28s}{'C++ Bus -> Py -> C++':>22s}{'Py -> Py -> Py':>18s}{'ratio':>8s}")
    for key, label in [("rtt_p50_us", "round trip p50 (us)"), ("rtt_p99_us", "round trip p99 (us)"),
                       ("publish_rate_hz", "publish rate (msg/s)"), ("echo_rate_hz", "echo rate (msg/s)")]:
        print(f"{label:28s}{cpp[key]:>22.1f}{py[key]:>18.1f}{cpp[key] / py[key]:>8.2f}")
    print(f"{'echoed / sent':28s}{cpp['echoed']:>15d}/{cpp['sent']:<6d}{py['echoed']:>11d}/{py['sent']:<6d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
