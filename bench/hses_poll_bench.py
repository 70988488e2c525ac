"""The daemon's DX200 state over HSES against the twin's emulator: the rate the poller reaches and the
latency of one position read, next to the baseline, the MotoPlus UDP state stream's packet rate from
the same emulator. All on 127.0.0.1 (free ports); every process started here is stopped.

usage: .venv/bin/python bench/hses_poll_bench.py [--build build] [--seconds 3]
Needs the C++ build (build/hses_poll_bench) and `arcloop twin dx200 --hses-port`.
"""
from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(binary: Path, *args) -> dict:
    out = subprocess.run([str(binary), *map(str, args)], capture_output=True, text=True, timeout=120)
    if out.returncode != 0:
        raise RuntimeError(f"{binary.name} {' '.join(map(str, args))}: {out.stderr.strip()}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", default=str(ROOT / "build"))
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--reads", type=int, default=2000)
    args = ap.parse_args()
    binary = Path(args.build) / "hses_poll_bench"
    if not binary.exists():
        print(f"hses_poll_bench: {binary} not built", file=sys.stderr)
        return 2
    stream_port = free_udp_port()
    emu = subprocess.Popen([sys.executable, "-m", "arcloop", "twin", "dx200", "--state-to",
                            f"127.0.0.1:{stream_port}", "--hses-port", "0"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        ready = json.loads(emu.stdout.readline())
        hses = ready["hses_port"]
        s = args.seconds
        stream = run(binary, "stream", stream_port, s)
        latency = run(binary, "latency", "127.0.0.1", hses, args.reads)
        polls = {hz: run(binary, "poll", "127.0.0.1", hses, hz, s) for hz in (100, 200, 500, 1000)}
        seq = run(binary, "poll", "127.0.0.1", hses, 200, s, "sequential")
        # Both at once: the emulator's stream while the daemon polls it at 200 Hz.
        both = subprocess.Popen([str(binary), "stream", str(stream_port), str(s)], stdout=subprocess.PIPE, text=True)
        during = run(binary, "poll", "127.0.0.1", hses, 200, s)
        stream_during = json.loads(both.communicate(timeout=60)[0].strip().splitlines()[-1])
    finally:
        emu.terminate()
        try:
            emu.wait(5)
        except subprocess.TimeoutExpired:
            emu.kill()
            emu.wait()

    def poll_line(name: str, p: dict) -> str:
        rt = p["round_trip_ms"]
        return (f"  {name:<44} {p['reached_hz']:7.1f} sets/s   timeouts {p['timeouts']}, bad {p['bad']}, "
                f"stale {p['stale']}; set round trip mean {rt['mean']:.2f} ms, max {rt['max']:.2f} ms")

    print("DX200 state into arcloopd from the twin's emulator (Python, 127.0.0.1, time scale 1), "
          f"{s:.0f} s each:")
    print(f"  {'baseline: UDP state stream (MotoPlus packet)':<44} {stream['packets_per_s']:7.1f} packets/s "
          f"(bad {stream['bad']}); {stream_during['packets_per_s']:.1f}/s while HSES polls at 200 Hz")
    for hz, p in polls.items():
        print(poll_line(f"HSES poller at {hz} Hz (5 reads per set)", p))
    print(poll_line("HSES poller at 200 Hz, one read at a time", seq))
    print(poll_line("HSES poller at 200 Hz, stream read meanwhile", during))
    print(f"  one position read (0x75 RB1) round trip: median {latency['median_us']:.0f} us, "
          f"p90 {latency['p90_us']:.0f} us, p99 {latency['p99_us']:.0f} us, max {latency['max_us']:.0f} us "
          f"({latency['reads']} reads, {latency['lost']} lost)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
