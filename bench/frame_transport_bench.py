#!/usr/bin/env python3
"""What moving one IR frame costs in CPU, per transport (issue 15's "100x real time" budget).

At 100x the camera's 30 frames per controller second are 3,000 frames per wall second, each a 320x240
Mono16 frame (153,600 bytes of pixels); on 2 cores the whole loop has 0.67 ms of CPU per frame
(docs/benchmarks.md, "The whole loop"). This benchmark measures the transport's part of it: one hop,
a publisher process and a subscriber process on 127.0.0.1, N frames as fast as the subscriber keeps
up, for

1. **Zenoh over mutual TLS** as the cell does it: the cell's keys (``arcloop.bus.certs.make_cell_keys``,
   what ``arcloop cell keys`` writes), the session config from ``arcloop.bus.session.zenoh_config_dict``
   (``tls``); the subscriber is the daemon (identity ``daemon``, it listens, so it runs the cell's access
   control), the publisher is the twin (identity ``twin``, connects) putting on
   ``arcloop/<cell>/camera/frame`` with congestion control BLOCK. The project's config leaves Zenoh's
   shared memory at its default (on, ``transport_optimization``: a put of more than 3 KB between two
   processes of one host goes through a /dev/shm segment, only a descriptor over the TLS link), so this
   is what the cell's frames do today; ``tls-noshm`` is the same with shared memory off, the bytes
   through TLS (what a twin or a supervisor on another host would pay);
2. **Zenoh over plain TCP**, the same otherwise (no certificates, so no access control either):
   ``tcp``, ``tcp-noshm``;
3. the baseline: **a raw loopback TCP socket** carrying the same bytes, length-prefixed
   (``sendmsg`` of the prefix and the payload, ``recv_into`` a buffer): the floor of one copy in and
   one out of the kernel (``raw``).

Both ends are Python processes, as in the cell (the twin, the supervisor; the daemon's Zenoh runs in its
embedded CPython): the subscriber takes each frame out with ``payload.to_bytes()`` from a
``FifoChannel`` (the daemon's receive path, less its copy into a std::string). Peer mode, multicast
scouting off, free ports chosen at run time. Nothing is dropped: the publisher blocks when the link's
queues are full and the subscriber's channel holds at most 64 frames (a bounded window); the frames a
run lost are counted. Each child measures its own CPU (user + system, all threads, getrusage) from the
first timed frame to the last one received, after a warm-up; wall time runs from the first put to the
last frame received. Medians of ``--reps`` repetitions (transports interleaved); the ratio is against the
raw socket in the same run.

    nice -n 10 .venv/bin/python bench/frame_transport_bench.py [--frames 3000] [--reps 3] [--small]
        [--transports tls,tls-noshm,tcp,tcp-noshm,raw] [-v]

``--small`` adds a 16 KB payload; ``tls-noacl`` and ``tls-noacl-noshm`` are TLS without the access
control (what it costs). The ``shm`` column counts the Zenoh segments mapped into the subscriber (0: the
frames came over the link). CPU per frame grows with the machine's load: quote the load with the figures.
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import resource
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python" / "supervisor"))

FRAME_BYTES = 320 * 240 * 2          # one A320 Mono16 frame's pixels
SMALL_BYTES = 16 * 1024
RATE_100X = 3000.0                    # frames per wall second at 100x (30 per controller second)
CORES = 2
BUDGET_US = CORES / RATE_100X * 1e6   # CPU per frame for everything on 2 cores at 100x: 666.7 us
WARM = 200                            # warm-up frames before the timed ones
WINDOW = 64                           # the subscriber's channel (frames in flight at most, besides the link)
WARM_MARK, END_MARK = b"WARM", b"END!"
TRANSPORTS = {"tls": "Zenoh mTLS+ACL, as the cell (SHM on)", "tls-noshm": "Zenoh mTLS+ACL, shared memory off",
              "tcp": "Zenoh plain TCP (SHM on)", "tcp-noshm": "Zenoh plain TCP, shared memory off",
              "tls-noacl": "Zenoh mTLS, no ACL (SHM on)", "tls-noacl-noshm": "Zenoh mTLS, no ACL, SHM off",
              "raw": "raw TCP socket (baseline)"}
DEFAULT_TRANSPORTS = "tls,tls-noshm,tcp,tcp-noshm,raw"
CELL = "bench"


def _cpu() -> tuple[float, float]:
    r = resource.getrusage(resource.RUSAGE_SELF)   # every thread of this process
    return r.ru_utime, r.ru_stime


def _shm_segments() -> int:
    """Zenoh shared-memory segments (/dev/shm/*.zenoh) mapped into this process: the frames came that way."""
    try:
        with open("/proc/self/maps") as f:
            return len({line.split()[-1] for line in f if line.rstrip().endswith(".zenoh")})
    except OSError:
        return -1


def _say(*parts) -> None:
    print(*parts, flush=True)


def _wait_line(word: str) -> None:
    line = sys.stdin.readline()
    if line.strip() != word:
        raise SystemExit(f"expected {word!r} from the parent, got {line!r}")


# ----------------------------------------------------------------------------------------- the children

def _zenoh_session(transport: str, role: str, port: int, keys_dir: str):
    import zenoh

    from arcloop.bus.session import zenoh_config_dict
    from arcloop.config.cell import TlsConfig, ZenohConfig

    tls = transport.startswith("tls")
    ep = f"{'tls' if tls else 'tcp'}/127.0.0.1:{port}"
    z = ZenohConfig(mode="peer", listen=[ep] if role == "sub" else [], connect=[ep] if role == "pub" else [],
                    multicast_scouting=False, allow_plain=not tls,
                    tls=TlsConfig(ca_certificate=f"{keys_dir}/ca.pem", certificate=f"{keys_dir}/{{identity}}.pem",
                                  private_key=f"{keys_dir}/{{identity}}.key") if tls else TlsConfig())
    z.validate()
    # The daemon listens (and runs the cell's access control on a TLS cell); the twin connects.
    conf = zenoh_config_dict(z, CELL, "daemon" if role == "sub" else "twin")
    if "-noacl" in transport:
        conf.pop("access_control", None)
    if transport.endswith("-noshm"):
        # Zenoh's default (1.x) moves a put of more than 3 KB between two processes of one host through a
        # shared-memory segment (/dev/shm), only a descriptor going over the link; off, the bytes go through it.
        conf.setdefault("transport", {})["shared_memory"] = {"enabled": False}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def child_sub(a: argparse.Namespace) -> None:
    """The daemon's end: receives until the END mark, reports CPU from the warm-up's end to the last frame."""
    size = a.size
    if a.transport == "raw":
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        _say("ready", srv.getsockname()[1])
        conn, _ = srv.accept()
        srv.close()
        buf = bytearray(max(size, 16))
        view = memoryview(buf)
        head = bytearray(4)

        def read_into(v: memoryview, n: int) -> None:
            got = 0
            while got < n:
                k = conn.recv_into(v[got:n], n - got, socket.MSG_WAITALL)
                if k == 0:
                    raise SystemExit("raw: the publisher closed the connection")
                got += k

        def recv() -> int | bytes:
            read_into(memoryview(head), 4)
            n = struct.unpack("!I", head)[0]
            read_into(view, n)
            return n if n == size else bytes(view[:n])
        close = conn.close
    else:
        import zenoh

        from arcloop.bus.keys import Keys

        session = _zenoh_session(a.transport, "sub", a.port, a.keys)
        sub = session.declare_subscriber(Keys(CELL).camera_frame, zenoh.handlers.FifoChannel(WINDOW))
        _say("ready", a.port)

        def recv() -> int | bytes:
            data = sub.handler.recv().payload.to_bytes()   # the daemon's path: the payload as bytes
            return len(data) if len(data) == size else data

        def close() -> None:
            sub.undeclare()
            session.close()

    while True:                                   # warm-up: the link, the TLS session, the allocator
        m = recv()
        if m == WARM_MARK:
            break
    t_warm, c0 = time.monotonic(), _cpu()
    _say("warm")
    got, bad, t_last = 0, 0, t_warm
    while True:
        m = recv()
        if m == END_MARK:
            break
        if m == size:
            got += 1
            t_last = time.monotonic()
        else:
            bad += 1
    c1 = _cpu()
    _say("result", json.dumps({"got": got, "bad": bad, "t_last": t_last, "user_s": c1[0] - c0[0],
                               "sys_s": c1[1] - c0[1], "shm_segments": _shm_segments()}))
    _wait_line("stop")
    close()


def child_pub(a: argparse.Namespace) -> None:
    """The twin's end: warm-up, then N frames as fast as the link takes them."""
    payload = os.urandom(a.size)                  # the same bytes object every time: no copy of ours
    if a.transport == "raw":
        s = socket.create_connection(("127.0.0.1", a.port))
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

        def put(data: bytes) -> None:
            parts = [memoryview(struct.pack("!I", len(data))), memoryview(data)]
            while parts:
                k = s.sendmsg(parts)
                while parts and k >= len(parts[0]):
                    k -= len(parts[0])
                    parts.pop(0)
                if parts and k:
                    parts[0] = parts[0][k:]
        close = s.close
    else:
        import zenoh

        from arcloop.bus.keys import Keys

        session = _zenoh_session(a.transport, "pub", a.port, a.keys)
        pub = session.declare_publisher(Keys(CELL).camera_frame, congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 20.0
        while not pub.matching_status.matching:   # the daemon's subscriber has reached us
            if time.monotonic() > deadline:
                raise SystemExit("zenoh: no matching subscriber after 20 s")
            time.sleep(0.01)
        put = pub.put

        def close() -> None:
            pub.undeclare()
            session.close()

    _say("ready")
    for _ in range(WARM):
        put(payload)
    put(WARM_MARK)
    _wait_line("go")
    c0 = _cpu()
    t0 = time.monotonic()
    for _ in range(a.frames):
        put(payload)
    put(END_MARK)
    t_put = time.monotonic()
    _say("sent")
    _wait_line("stop")                            # after the subscriber has them all: the link's tail counted
    c1 = _cpu()
    _say("result", json.dumps({"t0": t0, "t_put": t_put, "user_s": c1[0] - c0[0], "sys_s": c1[1] - c0[1]}))
    close()


# ----------------------------------------------------------------------------------------- the parent

class Child:
    """One child process with line-wise stdout read by a thread (so every wait has a timeout)."""

    def __init__(self, argv: list[str], log: Path) -> None:
        self.log = log
        self._err = open(log, "w")
        self.p = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._err, text=True,
                                  bufsize=1)
        self.lines: queue.Queue[str | None] = queue.Queue()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.p.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def expect(self, word: str, timeout: float) -> str:
        try:
            line = self.lines.get(timeout=timeout)
        except queue.Empty:
            raise RuntimeError(f"{self.name}: no {word!r} within {timeout:.0f} s{self._tail()}") from None
        if line is None or not line.startswith(word):
            raise RuntimeError(f"{self.name}: expected {word!r}, got {line!r}{self._tail()}")
        return line[len(word):].strip()

    def send(self, word: str) -> None:
        self.p.stdin.write(word + "\n")
        self.p.stdin.flush()

    @property
    def name(self) -> str:
        return self.log.stem

    def _tail(self) -> str:
        self._err.flush()
        try:
            text = self.log.read_text()[-1500:].strip()
        except OSError:
            text = ""
        return f" (exit {self.p.poll()}); stderr: {text}" if text else f" (exit {self.p.poll()})"

    def stop(self) -> None:
        if self.p.poll() is None:
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.terminate()
                try:
                    self.p.wait(5)
                except subprocess.TimeoutExpired:
                    self.p.kill()
                    self.p.wait(5)
        self._err.close()


def run_once(transport: str, size: int, frames: int, keys_dir: Path, folder: Path, tag: str) -> dict:
    from arcloop.util.netutil import free_tcp_port

    me = [sys.executable, str(Path(__file__).resolve())]
    common = ["--transport", transport, "--size", str(size), "--frames", str(frames), "--keys", str(keys_dir)]
    port = 0 if transport == "raw" else free_tcp_port()
    sub = pub = None
    try:
        sub = Child(me + ["--role", "sub", "--port", str(port)] + common, folder / f"sub-{tag}.log")
        port = int(sub.expect("ready", 30))
        pub = Child(me + ["--role", "pub", "--port", str(port)] + common, folder / f"pub-{tag}.log")
        pub.expect("ready", 30)
        sub.expect("warm", 60)
        pub.send("go")
        pub.expect("sent", 120 + frames * size / 20e6)
        r_sub = json.loads(sub.expect("result", 30))
        pub.send("stop")
        r_pub = json.loads(pub.expect("result", 30))
        sub.send("stop")
    except BaseException:
        for c in (pub, sub):
            if c is not None and c.p.poll() is None:
                c.p.kill()
        raise
    finally:
        for c in (pub, sub):
            if c is not None:
                try:
                    c.p.stdin.close()
                except OSError:
                    pass
                c.stop()
    wall = r_sub["t_last"] - r_pub["t0"]
    got = r_sub["got"]
    pub_cpu, sub_cpu = r_pub["user_s"] + r_pub["sys_s"], r_sub["user_s"] + r_sub["sys_s"]
    return {"transport": transport, "size": size, "frames": frames, "got": got, "dropped": frames - got,
            "bad": r_sub["bad"], "shm_segments": r_sub["shm_segments"], "wall_s": wall,
            "fps": got / wall if wall > 0 else float("nan"),
            "mb_s": got * size / wall / 1e6 if wall > 0 else float("nan"),
            "pub_us": pub_cpu / frames * 1e6, "sub_us": sub_cpu / max(got, 1) * 1e6,
            "pub_sys_share": r_pub["sys_s"] / pub_cpu if pub_cpu else 0.0,
            "sub_sys_share": r_sub["sys_s"] / sub_cpu if sub_cpu else 0.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=3000, help="timed frames per run (default 3000: 1 s at 100x)")
    ap.add_argument("--reps", type=int, default=3, help="repetitions of each transport (medians)")
    ap.add_argument("--small", action="store_true", help=f"also a {SMALL_BYTES}-byte payload")
    ap.add_argument("--transports", default=DEFAULT_TRANSPORTS, help="comma list of " + ", ".join(TRANSPORTS))
    ap.add_argument("-v", "--verbose", action="store_true", help="one JSON line per run")
    # the children's
    ap.add_argument("--role", choices=("pub", "sub"), help=argparse.SUPPRESS)
    ap.add_argument("--transport", help=argparse.SUPPRESS)
    ap.add_argument("--size", type=int, default=FRAME_BYTES, help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--keys", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role is not None:   # a child ends with its parent, however the parent ends
        from arcloop.daemon.process import die_with_parent

        die_with_parent()
    if a.role == "sub":
        child_sub(a)
        return 0
    if a.role == "pub":
        child_pub(a)
        return 0

    import signal

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))   # the children are stopped on the way out
    transports = [t.strip() for t in a.transports.split(",") if t.strip()]
    for t in transports:
        if t not in TRANSPORTS:
            ap.error(f"--transports: unknown {t!r} (one of {', '.join(TRANSPORTS)})")
    if "raw" not in transports:
        transports.append("raw")                  # the baseline is always measured
    sizes = [FRAME_BYTES] + ([SMALL_BYTES] if a.small else [])
    from arcloop.bus.certs import make_cell_keys

    load0 = os.getloadavg()
    t_start = time.monotonic()
    runs: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="arcloop-frame-bench-") as tmp:
        folder = Path(tmp)
        keys = make_cell_keys(folder / "keys", cell=CELL)   # what `arcloop cell keys` writes
        for rep in range(a.reps):
            for size in sizes:
                for t in transports:              # interleaved: the machine's load falls on every transport
                    r = run_once(t, size, a.frames, keys.folder, folder, f"{t}-{size}-{rep}")
                    runs.append(r)
                    if a.verbose:
                        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in r.items()}),
                              flush=True)
    load1 = os.getloadavg()
    import importlib.metadata

    import zenoh

    shm = json.loads(zenoh.Config().get_json("transport/shared_memory"))
    opt = shm.get("transport_optimization", {})
    print(f"eclipse-zenoh {importlib.metadata.version('eclipse-zenoh')}; its default shared memory: enabled "
          f"{shm.get('enabled')}, transport optimization {opt.get('enabled')} (puts > "
          f"{opt.get('message_size_threshold')} B, pool {opt.get('pool_size', 0) / 2**20:.0f} MiB); the cell's "
          f"config keeps the default, the -noshm transports turn it off")
    print(f"One hop of an IR frame, publisher -> subscriber on 127.0.0.1 (peer mode, no scouting), {a.frames} "
          f"frames after {WARM} warm-up, medians of {a.reps}; load average {load0[0]:.1f} -> {load1[0]:.1f} on "
          f"{os.cpu_count()} CPUs, {time.monotonic() - t_start:.0f} s")
    print(f"100x budget: {RATE_100X:.0f} frames/s on {CORES} cores = {BUDGET_US:.0f} us of CPU per frame for "
          f"everything (render, transport, tracking, recording)")
    for size in sizes:
        med = {}
        for t in transports:
            rs = [r for r in runs if r["transport"] == t and r["size"] == size]
            med[t] = {k: statistics.median(r[k] for r in rs) for k in ("fps", "mb_s", "pub_us", "sub_us")}
            med[t]["total_us"] = statistics.median(r["pub_us"] + r["sub_us"] for r in rs)
            med[t]["dropped"] = sum(r["dropped"] + r["bad"] for r in rs)
            med[t]["sys"] = statistics.median((r["pub_sys_share"] + r["sub_sys_share"]) / 2 for r in rs)
            med[t]["shm"] = min(r["shm_segments"] for r in rs)
        base = med["raw"]["total_us"]
        print()
        print(f"payload {size:,} bytes")
        print(f"{'transport':36s} {'frames/s':>9s} {'MB/s':>7s} {'send us':>8s} {'recv us':>8s} {'total us':>9s} "
              f"{'x raw':>6s} {'sys':>4s} {'shm':>3s} {'lost':>5s}")
        for t in transports:
            m = med[t]
            print(f"{TRANSPORTS[t]:36s} {m['fps']:9.0f} {m['mb_s']:7.0f} {m['pub_us']:8.1f} {m['sub_us']:8.1f} "
                  f"{m['total_us']:9.1f} {m['total_us'] / base:6.2f} {m['sys'] * 100:3.0f}% {m['shm']:3d} "
                  f"{m['dropped']:5d}")
        if size != FRAME_BYTES:
            continue
        print(f"what it implies at {RATE_100X:.0f} frames/s (100x), the transport alone (two hops: twin -> daemon -> "
              f"supervisor, estimated as twice one hop):")
        print(f"{'':36s} {'one hop':>22s} {'two hops':>22s}   at most, on 2 cores")
        print(f"{'transport':36s} {'cores':>8s} {'of 2 cores':>13s} {'cores':>8s} {'of 2 cores':>13s}   "
              f"frames/s over 2 hops")
        for t in transports:
            us = med[t]["total_us"]
            one = us * RATE_100X / 1e6
            print(f"{TRANSPORTS[t]:36s} {one:8.2f} {one / CORES * 100:12.0f}% {2 * one:8.2f} "
                  f"{2 * one / CORES * 100:12.0f}%   {CORES * 1e6 / (2 * us):8.0f}")
        print(f"(the share of 2 cores is the share of the {BUDGET_US:.0f} us per frame budget)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
