"""Test support: runs one scenario of the twin's GigE Vision camera in a network namespace of its own
(:mod:`_private_network`) and prints its result as one JSON line. test_twin_gv_camera.py runs it as a
subprocess, so the test process keeps its own network. Not for production code.

usage: python _gv_probe.py feed N RATE PACKET_SIZE   GvCameraFeed + a GigE Vision client (_gv_reader.py)
       python _gv_probe.py burst N QUEUE             N frames at once into a QUEUE-frame feed, no client
       python _gv_probe.py port-taken                3956 held by someone else: the error start() raises
       python _gv_probe.py twin [client]             a dry-run job on a twin cell whose camera is genicam
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _private_network import enter_private_network  # noqa: E402

PRIVATE = enter_private_network()   # first, while this process has one thread

import numpy as np  # noqa: E402

from arcloop.bus.frames import encode_frame  # noqa: E402
from arcloop.twin.gv_feed import GvCameraError, GvCameraFeed  # noqa: E402

T0_NS, DT_NS = 5_000_000_000, 33_333_333     # the twin's controller clock: 30 frames per second
W, H = 320, 240
_R, _C = np.mgrid[0:H, 0:W].astype(np.uint64)


def pattern(k: int) -> np.ndarray:
    """Frame k's pixels: no other frame has them."""
    return ((k * 40503 + _R * 331 + _C * 7) & 0xFFFF).astype(np.uint16)


def message(k: int) -> bytes:
    return encode_frame(pattern(k), T0_NS + k * DT_NS, k)


def wait_streaming(feed: GvCameraFeed, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if feed.status()["streaming"]:
            return True
        time.sleep(0.01)
    return False


def feed_scenario(n: int, rate: float, packet_size: int) -> dict:
    feed = GvCameraFeed(W, H, queue_frames=64)
    ready = feed.start()
    reader = subprocess.Popen(["/usr/bin/python3", str(HERE / "_gv_reader.py"), str(n), str(packet_size)],
                              stdout=subprocess.PIPE, text=True)
    try:
        hello = json.loads(reader.stdout.readline() or "{}")
        streaming = wait_streaming(feed, 5.0)
        msgs = [message(k) for k in range(n)]      # encoded ahead: the feed, not numpy, is measured
        crcs = [zlib.crc32(pattern(k).tobytes()) for k in range(n)]
        start = time.monotonic()
        for i, m in enumerate(msgs):
            feed.send(m)
            delay = start + (i + 1) / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        result = json.loads(reader.stdout.readline() or "{}")
        wall_s = time.monotonic() - start
        reader.wait(10)
    finally:
        if reader.poll() is None:
            reader.kill()
            reader.wait()
    final = feed.stop()
    frames = result.get("frames", [])
    return {"private": PRIVATE, "ready": ready, "hello": hello, "streaming": streaming, "n": n,
            "received": len(frames), "extra": result.get("extra"), "wall_s": wall_s,
            "indices": [(f[0] - T0_NS) / DT_NS for f in frames],
            "crc_ok": sum(1 for f in frames
                          if 0 <= (f[0] - T0_NS) // DT_NS < n and f[3] == crcs[(f[0] - T0_NS) // DT_NS]),
            "status_ok": sum(1 for f in frames if f[2] == 0),
            "frame_ids": [f[1] for f in frames], "feed": feed.status(), "final": final}


def burst_scenario(n: int, queue_frames: int) -> dict:
    feed = GvCameraFeed(W, H, queue_frames=queue_frames)
    feed.start()
    msg = [message(k) for k in range(n)]
    accepted = sum(1 for m in msg if feed.send(m))
    final = feed.stop()
    after_stop = feed.send(msg[0])
    return {"private": PRIVATE, "n": n, "accepted": accepted, "after_stop": after_stop, "feed": feed.status(),
            "final": final}


def port_taken_scenario() -> dict:
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 3956))
    feed = GvCameraFeed(W, H, stderr=subprocess.PIPE)
    try:
        feed.start(timeout_s=5.0)
        return {"private": PRIVATE, "error": None}
    except GvCameraError as e:
        err = feed._proc.stderr.read().decode() if feed._proc and feed._proc.stderr else ""
        return {"private": PRIVATE, "error": str(e), "stderr": err, "running": feed.running}
    finally:
        s.close()


def twin_scenario(with_client: bool) -> dict:
    """A dry-run job (no ARCON) on a twin cell with camera.source.kind genicam: the camera renders while it
    runs; every frame published on Zenoh also goes to the GigE Vision camera, and (``with_client``) a GigE
    Vision client reads them."""
    import re

    from arcloop.bus import frames as zframes
    from arcloop.bus.keys import Keys
    from arcloop.bus.session import open_session
    from arcloop.config import schema
    from arcloop.config.cell import CellConfig, ZenohConfig, load_cell_config
    from arcloop.config.process import load_process
    from arcloop.dx200.client import Dx200Client
    from arcloop.inform import WriterConfig, layer_job_from_plan, write_layer_job
    from arcloop.plan import planner
    from arcloop.twin.cell import TwinCell, TwinSettings
    from arcloop.twin.plant import default_plant_params
    from arcloop.util.netutil import free_tcp_port
    from arcloop.util.paths import REPO

    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    data = schema.to_dict(load_cell_config(REPO / "config/cell.yaml"))
    # the GenICam source does not follow the daemon's idle rate (config.md): idle_fps 0
    data["camera"]["source"].update({"kind": "genicam", "uri": "127.0.0.1", "idle_fps": 0.0})
    cfg = schema.from_mapping(CellConfig, data, "<genicam twin>")
    port = free_tcp_port()
    a = open_session(ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
    b = open_session(ZenohConfig(mode="peer", connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
    zenoh_t: list[int] = []
    sub = b.declare_subscriber(Keys(cfg.cell).camera_frame,
                               lambda s: zenoh_t.append(zframes.decode_frame(s.payload.to_bytes())[0].timestamp_ns))
    cell = TwinCell(cfg, plan, default_plant_params(), a, None, TwinSettings(time_scale=20.0, fps=30.0))
    written = write_layer_job(layer_job_from_plan(plan, 3), WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0))
    dry = "".join(ln for ln in written.files[written.main + ".JBI"].splitlines(keepends=True)
                  if not re.match(r"ARCO[NF]\b", ln))
    reader = None
    time.sleep(0.3)
    ports = cell.start()
    try:
        if with_client:
            reader = subprocess.Popen(["/usr/bin/python3", str(HERE / "_gv_reader.py"), "0", "8192"],
                                      stdout=subprocess.PIPE, text=True)
            json.loads(reader.stdout.readline() or "{}")
            wait_streaming(cell.gv_camera, 5.0)
        c = Dx200Client("127.0.0.1", cell.emu.ports["command_port"], cell.emu.ports["ftp_port"], timeout_s=3.0)
        with c:
            c.upload_job(written.main + ".JBI", dry)
            c.svon(True)
            c.start(written.main)
            c.wait_until(lambda s: not s.running, 60, 0.02)
        gv_frames = json.loads(reader.stdout.readline() or "{}").get("frames", []) if reader else []
        deadline = time.monotonic() + 5
        while len(zenoh_t) < cell.frames_sent and time.monotonic() < deadline:
            time.sleep(0.02)
        status = cell.status()
    finally:
        if reader is not None and reader.poll() is None:
            reader.kill()
            reader.wait()
        cell.stop()
        sub.undeclare()
        b.close()
        a.close()
    return {"private": PRIVATE, "ports": ports, "frames_sent": cell.frames_sent, "status_gv": status["gv_camera"],
            "final_gv": cell.gv_camera.status() if cell.gv_camera else None, "zenoh_t": zenoh_t,
            "gv_t": [f[0] for f in gv_frames], "gv_status_ok": sum(1 for f in gv_frames if f[2] == 0)}


def main() -> int:
    mode = sys.argv[1]
    if mode == "feed":
        out = feed_scenario(int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]))
    elif mode == "burst":
        out = burst_scenario(int(sys.argv[2]), int(sys.argv[3]))
    elif mode == "port-taken":
        out = port_taken_scenario()
    elif mode == "twin":
        out = twin_scenario(with_client=len(sys.argv) > 2 and sys.argv[2] == "client")
    else:
        raise SystemExit(f"unknown scenario {mode}")
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
