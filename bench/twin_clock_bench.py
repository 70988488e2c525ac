#!/usr/bin/env python3
"""The twin's per-frame and per-layer costs outside the renderer, each next to the previous code path
measured in the same run (issue 15, "100x real time"):

1. **state packet**: one DX200 state packet from the emulator's state, the core's encoder from the joint
   angles (:class:`arcloop.twin.dx200.state_packet.PacketEncoder`, ``core.Dx200StateEncoder``) against the
   previous path, the probed-layout Python encoder (kept here as the baseline), and for scale a
   ``core.Dx200State`` built from the state and encoded by the core (``dx_state.encode(state.packet())``).
2. **clock + camera per controller second**: layer 5 of the demonstration tube run by the DX200 emulator
   at time scale 100 (the demo's; 52 ms of controller time per clock step), state stream to a UDP socket on 127.0.0.1, a camera at 30 frames
   per controller second drawing each frame with the core's rasterizer at the torch's pose (FK) and
   encoding its message (the twin's camera, less the plant and the Zenoh publication): CPU seconds of
   the process per controller second of the job. Current: frames taken on the clock's thread at their
   instants (``emu.instants``); baseline: the previous hand-off (a camera thread released by the clock's
   gate through a condition, as ``TwinCell`` had it) with the previous packet path.
3. **per-layer protocol overhead**: what the supervisor's side of a layer costs in wall time besides
   the welding, against the emulator at time scale 100 while its clock runs a weld job in the background
   (the twin's clock thread is busy): upload of the layer's weld job (FTP, `Dx200Client.upload_job`) and a
   one-line job START -> END seen (`watch_job`). Current: the FTP server polls without a sleep, GIL
   switch interval 0.5 ms (the twin's); baseline: a fixed 5 ms sleep per FTP poll and Python's 5 ms
   default switch interval.

    .venv/bin/python bench/twin_clock_bench.py [--quick]

Medians; the machine is shared, so ratios mean more than the absolute figures.
"""
from __future__ import annotations

import argparse
import math
import struct
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python" / "supervisor"))

from arcloop import core  # noqa: E402
from arcloop.config.process import load_process  # noqa: E402
from arcloop.dx200 import constants as dx  # noqa: E402
from arcloop.dx200 import state as dx_state  # noqa: E402
from arcloop.dx200.client import Dx200Client  # noqa: E402
from arcloop.inform import WriterConfig, layer_job_from_plan, write_layer_job  # noqa: E402
from arcloop.loop.job_watch import watch_job  # noqa: E402
from arcloop.loop.sequencer import end_line_of  # noqa: E402
from arcloop.plan import planner  # noqa: E402
from arcloop.twin.dx200 import ftp as ftp_mod  # noqa: E402
from arcloop.twin.dx200.controller import ControllerState  # noqa: E402
from arcloop.twin.dx200.emulator import Dx200Emulator  # noqa: E402
from arcloop.twin.dx200.state_packet import PacketEncoder  # noqa: E402
from arcloop.twin.renderer import Renderer, RendererConfig, Scene  # noqa: E402

FPS = 30.0

#: (field, length) of the packet's fields the emulator fills, in the order of the joint vector below
_JOINT_FIELDS = (("robot1", 6, "MA2010"), ("robot2", 6, "MA1440"), ("station", 2, "D500B"))
_SCALARS = ("clock", "flags", "job_line", "job_step")


def _probe_layout() -> tuple[dict[str, int], np.ndarray, np.ndarray]:
    """(scalar field -> word, word of each joint's pulses, word of each joint's 0.0001 deg), from the core."""
    base = 1_000_000
    kw: dict[str, object] = {}
    value_of: dict[int, tuple[str, int]] = {}
    n = 0
    for name in _SCALARS:
        n += 1
        kw[name] = base + n
        value_of[base + n] = (name, 0)
    for kind in ("pulses", "deg_e4"):
        for machine, count, _ in _JOINT_FIELDS:
            vals = []
            for j in range(count):
                n += 1
                vals.append(base + n)
                value_of[base + n] = (f"{machine}_{kind}", j)
            kw[f"{machine}_{kind}"] = np.array(vals, np.int32)
    words = np.frombuffer(dx_state.encode(dx_state.Dx200State(**kw)), "<i4")
    where: dict[tuple[str, int], int] = {}
    for i, w in enumerate(words):
        if int(w) in value_of:
            where[value_of[int(w)]] = i
    if len(where) != len(value_of):
        raise RuntimeError("the core's DX200 state packet layout did not probe: "
                           f"{len(value_of) - len(where)} fields not found")
    scalars = {name: where[(name, 0)] for name in _SCALARS}
    pulses = np.array([where[(f"{m}_pulses", j)] for m, c, _ in _JOINT_FIELDS for j in range(c)])
    deg = np.array([where[(f"{m}_deg_e4", j)] for m, c, _ in _JOINT_FIELDS for j in range(c)])
    return scalars, pulses, deg


class ProbedLayoutEncoder:
    """The baseline: the emulator's encoder before the core's (the layout probed from the core's codec, the
    words filled from Python floats and packed)."""

    def __init__(self) -> None:
        scalars, i_pulses, i_deg = _probe_layout()
        self._i_clock, self._i_flags = scalars["clock"], scalars["flags"]
        self._i_line, self._i_step = scalars["job_line"], scalars["job_step"]
        ppd = [float(x) for _, _, m in _JOINT_FIELDS for x in dx.PULSES_PER_DEG[m]]
        self._joints = list(zip(i_pulses.tolist(), i_deg.tolist(), ppd))
        self._words = [0] * (dx_state.STATE_BYTES // 4)
        self._struct = struct.Struct(f"<{len(self._words)}i")

    def encode(self, sim_time: float, robot_q: np.ndarray, robot2_q: np.ndarray, station_q: np.ndarray,
               flags: int, job_line: int, job_step: int) -> bytes:
        w = self._words
        q = robot_q.tolist() + robot2_q.tolist() + station_q.tolist()
        # Python floats, the same arithmetic as rad_to_pulses and deg_e4 (math.degrees multiplies by the
        # same 180/pi as np.degrees; round() and np.rint both round half to even): bit-identical words
        for (ip, idg, ppd), x in zip(self._joints, q):
            d = math.degrees(x)
            w[ip] = round(d * ppd)
            w[idg] = round(d * 1e4)
        w[self._i_clock] = round(sim_time * 1000.0) & 0x7FFFFFFF
        w[self._i_flags] = flags
        w[self._i_line] = job_line
        w[self._i_step] = job_step
        return self._struct.pack(*w)


def med_us(fn, n: int, runs: int = 7) -> float:
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        ts.append((time.perf_counter() - t) / n * 1e6)
    return statistics.median(ts)


def bench_packet(quick: bool) -> None:
    s = ControllerState()
    rng = np.random.default_rng(1)
    s.robot_q, s.robot2_q, s.station_q = rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 2)
    s.sim_time, s.running, s.servo_on, s.job_line, s.job_step = 123.456, True, True, 42, 21
    enc = PacketEncoder()
    base = ProbedLayoutEncoder()
    assert s.packet_bytes(enc) == dx_state.encode(s.packet()) == s.packet_bytes(base)
    n = 2000 if quick else 10000
    new = med_us(lambda: s.packet_bytes(enc), n)
    old = med_us(lambda: s.packet_bytes(base), n)
    struct_path = med_us(lambda: dx_state.encode(s.packet()), n)
    print(f"state packet: core encoder {new:6.2f} us | previous (probed-layout Python encoder) {old:6.2f} us"
          f" | {old / new:4.1f}x | (core.Dx200State + encode: {struct_path:6.2f} us)")


class _Camera:
    """The twin camera's work per frame, less the plant and Zenoh: torch FK, draw, frame message."""

    def __init__(self, emu: Dx200Emulator) -> None:
        self.emu = emu
        self.model = emu.kinematics.model
        self.renderer = Renderer(RendererConfig(width=320, height=240, fps=FPS), backend="core")
        self.frames = 0
        self.next_t = 0.0

    def take(self) -> None:
        snap = self.emu.snapshot()
        if not snap.running:
            return
        X = np.asarray(core.forward_kinematics(self.model, "ma2010", snap.robot_q))
        p_C = np.array([X[0, 3] * 1e-3, X[1, 3] * 1e-3, 500.0])   # a point in front of the camera
        frame = self.renderer.render(Scene(t_ns=int(snap.time_s * 1e9), arc_on=snap.arc_on, p_C_arc=p_C,
                                           hotness=1.0, job_line=snap.line, layer=5))
        frame.message()
        self.frames += 1


class _Instants(_Camera):
    def next_instant(self) -> float:
        return self.next_t

    def at_instant(self, t: float, after_job: bool = False) -> None:
        self.take()
        self.next_t = t + 1.0 / FPS

    def after_step(self) -> None:
        pass

    def after_job_horizon_s(self) -> float:
        return 1.0 / FPS + 1e-3


class _GateThread(_Camera):
    """The previous hand-off: the clock's gate waits on a condition until the camera thread took every
    frame before the target time."""

    def __init__(self, emu: Dx200Emulator) -> None:
        super().__init__(emu)
        self.cv = threading.Condition()
        self.target = 0.0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.loop, daemon=True)
        self.thread.start()

    def gate(self, target: float) -> None:
        with self.cv:
            self.target = target
            self.cv.notify_all()
            while self.next_t <= target and not self.stop.is_set():
                self.cv.wait(2.0)

    def loop(self) -> None:
        while not self.stop.is_set():
            with self.cv:
                while self.target < self.next_t and not self.stop.is_set():
                    self.cv.wait(0.1)
                t = self.next_t
            self.take()
            with self.cv:
                self.next_t = max(t + 1.0 / FPS, self.next_t)
                self.cv.notify_all()


def _layer_job():
    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    return write_layer_job(layer_job_from_plan(plan, 5), WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0))


def _run_job(emu: Dx200Emulator, written, wait: bool = True) -> Dx200Client:
    c = Dx200Client("127.0.0.1", emu.ports["command_port"], emu.ports["ftp_port"], timeout_s=10.0)
    for f, text in written.files.items():
        c.upload_job(f, text)
    c.connect()
    c.svon(True)
    c.start(written.main)
    if wait:
        c.wait_until(lambda s: s.running, 5, 0.001)
        c.wait_until(lambda s: not s.running, 600, 0.005)
    return c


def bench_clock(written, quick: bool) -> None:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    results: dict[str, list[float]] = {"current": [], "previous": []}
    frames: dict[str, int] = {}
    for _ in range(1 if quick else 3):
        for kind in ("current", "previous"):
            with tempfile.TemporaryDirectory() as d:
                emu = Dx200Emulator(time_scale=100.0, jobs_dir=Path(d) / "JOB", state_to=sink.getsockname())
                emu.idle_clock = False
                original = ControllerState.packet_bytes
                if kind == "current":
                    cam = _Instants(emu)
                    emu.instants = cam
                else:
                    cam = _GateThread(emu)
                    emu.gate = cam.gate
                    ControllerState.packet_bytes = lambda self, enc: dx_state.encode(self.packet())
                try:
                    emu.start()
                    c0, t0 = time.process_time(), emu.sim_time
                    c = _run_job(emu, written)
                    cpu, sim = time.process_time() - c0, emu.sim_time - t0
                    c.close()
                finally:
                    ControllerState.packet_bytes = original
                    if isinstance(cam, _GateThread):
                        cam.stop.set()
                        with cam.cv:
                            cam.cv.notify_all()
                    emu.stop()
                results[kind].append(cpu / sim * 1e3)
                frames[kind] = cam.frames
    sink.close()
    cur, prev = statistics.median(results["current"]), statistics.median(results["previous"])
    print(f"clock + camera, one layer job ({frames['current']} / {frames['previous']} frames): frames on the clock {cur:6.1f} ms CPU per "
          f"controller s | previous (camera thread + gate, core packets) {prev:6.1f} ms | {prev / cur:4.2f}x")


def bench_layer_protocol(written, quick: bool) -> None:
    """Upload + a one-line job's START -> END seen, while the clock runs a weld job (busy)."""
    from arcloop.inform.writer import write_dwell_job

    # a job name per repetition (the watch proves a job too short to be seen running by its cursor moving
    # onto its END: not when it stood there from the same job's last run)
    waits = [write_dwell_job(f"BENCH_WAIT{i}", 0.01) for i in range(2 * 8)]
    out: dict[str, list[float]] = {"current": [], "previous": []}
    serve_now = ftp_mod.JobFtpServer.serve

    def serve_with_sleep(self, stop):   # the previous FTP loop: a fixed 5 ms sleep after each poll
        self._served = True
        try:
            while not stop.is_set():
                self._server.ioloop.loop(timeout=0.05, blocking=False)
                time.sleep(0.005)
        finally:
            self._server.close_all()

    reps = 3 if quick else 8
    for kind in ("current", "previous"):
        ftp_mod.JobFtpServer.serve = serve_now if kind == "current" else serve_with_sleep
        sys.setswitchinterval(0.0005 if kind == "current" else 0.005)
        try:
            with tempfile.TemporaryDirectory() as d:
                # two controllers: one welding (its clock busy) in the same process, one answering
                busy = Dx200Emulator(time_scale=100.0, jobs_dir=Path(d) / "B")
                cam = _Instants(busy)
                busy.instants = cam
                emu = Dx200Emulator(time_scale=100.0, jobs_dir=Path(d) / "JOB")
                with busy, emu:
                    bc = _run_job(busy, written, wait=False)
                    c = Dx200Client("127.0.0.1", emu.ports["command_port"], emu.ports["ftp_port"], timeout_s=10.0)
                    c.connect()
                    for rep in range(reps):
                        wait = waits[rep + (8 if kind == "previous" else 0)]
                        end = end_line_of(next(iter(wait.files.values())), wait.main)
                        t = time.perf_counter()
                        for f, text in written.files.items():
                            c.upload_job(f, text)
                        for f, text in wait.files.items():
                            c.upload_job(f, text)
                        v = watch_job(c, wait.main, end, 30.0)
                        assert v.ok, v.reason
                        out[kind].append(time.perf_counter() - t)
                    c.close()
                    bc.close()
        finally:
            ftp_mod.JobFtpServer.serve = serve_now
            sys.setswitchinterval(0.005)
    cur, prev = statistics.median(out["current"]) * 1e3, statistics.median(out["previous"]) * 1e3
    if "-v" in sys.argv:
        print({k: [round(x * 1e3, 1) for x in v] for k, v in out.items()})
    print(f"per-layer protocol (2 uploads + a short job's START..END), a weld job running: {cur:6.1f} ms | previous "
          f"(5 ms FTP poll sleep, 5 ms GIL switch) {prev:6.1f} ms | {prev / cur:4.2f}x")


def main() -> int:
    ap = argparse.ArgumentParser(description="twin clock, packet and per-layer protocol costs vs the previous path")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("-v", action="store_true", help="every repetition's figure")
    a = ap.parse_args()
    bench_packet(a.quick)
    written = _layer_job()
    bench_clock(written, a.quick)
    bench_layer_protocol(written, a.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
