#!/usr/bin/env python3
"""The twin's CPU per camera frame, the whole instant on the emulator's clock: the interpreter's step to
the frame's time (the TCP-linear IK), the scene (the three machines' kinematics, the true hand-eye and
surface, the arc point), the render into the frame message, and the state packets between frames.

A TwinCell (the demonstration tube, config/cell.yaml, no Zenoh session: the messages are made and
dropped, nothing is published; the state stream to a socket on 127.0.0.1) runs one layer's weld job through its own FTP and command servers at
time scale 1000 (the clock runs as fast as the host lets it; ``--time-scale 100``: the demo's); the figure is the process's CPU seconds
(time.process_time: user + system, every thread) per frame taken. Current: ``renderer auto`` (the C++
core: core.TwinArcScene, IrRasterizer.render_message); baseline, in the same run: ``renderer python``
(the NumPy reference renderer and the NumPy geometry through single core calls, the path the core
replaced). Medians of ``--repeats`` runs of each, alternating.

    .venv/bin/python bench/twin_frame_bench.py [--layer 5] [--repeats 3]
"""
from __future__ import annotations

import argparse
import dataclasses
import socket
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python" / "supervisor"))

from arcloop.config.cell import load_cell_config  # noqa: E402
from arcloop.config.process import load_process  # noqa: E402
from arcloop.dx200.client import Dx200Client  # noqa: E402
from arcloop.inform import WriterConfig, layer_job_from_plan, write_layer_job  # noqa: E402
from arcloop.loop.job_watch import watch_job  # noqa: E402
from arcloop.loop.sequencer import end_line_of  # noqa: E402
from arcloop.plan import planner  # noqa: E402
from arcloop.twin.cell import TwinCell, TwinSettings  # noqa: E402
from arcloop.twin.plant import default_plant_params  # noqa: E402


def one_run(plan, cfg, layer: int, renderer: str, state_to: tuple[str, int],
            time_scale: float = 1000.0) -> tuple[float, int, float]:
    """(CPU s per frame, frames, controller s) of one weld job on a fresh TwinCell."""
    cell = TwinCell(cfg, plan, default_plant_params(), None, state_to,
                    TwinSettings(time_scale=time_scale, seed=3, renderer=renderer))
    written = write_layer_job(layer_job_from_plan(plan, layer), WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0))
    cell.emu.start()
    cell.emu.instants = cell     # the camera on the clock, as TwinCell.start attaches it (no session here)
    try:
        with Dx200Client("127.0.0.1", cell.emu.ports["command_port"], cell.emu.ports["ftp_port"],
                         ftp_user=cfg.controller.ftp_user, ftp_password=cfg.controller.ftp_password,
                         timeout_s=10.0) as c:
            c.upload_jobs(written.files)
            t0, sim0 = time.process_time(), cell.emu.sim_time
            taken0 = cell.renderer.index
            # the supervisor's job watch, polling every 50 ms only: the clock thread is what is measured
            verdict = watch_job(c, written.main, end_line_of(written.files[f"{written.main}.JBI"], written.main),
                                timeout_s=300.0, poll_s=0.05, fast_s=0.0)
            cpu = time.process_time() - t0
            if not verdict.ok:
                raise SystemExit(f"twin_frame_bench: the weld job did not run to its END: {verdict.reason}")
            frames = cell.renderer.index - taken0
            return cpu / max(frames, 1), frames, cell.emu.sim_time - sim0
    finally:
        cell.emu.stop()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--layer", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--time-scale", type=float, default=1000.0,
                    help="the clock's bound (1000: as fast as the host lets it; 100: the demo's)")
    args = ap.parse_args()
    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45_lab_seam.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    cfg = load_cell_config(REPO / "config/cell.yaml")
    cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, ftp_password="bench"))
    runs: dict[str, list[float]] = {"auto": [], "python": []}
    frames = sim = 0.0
    # the state stream goes to a socket of ours on 127.0.0.1 (read by nobody: the kernel drops what overflows)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        for _ in range(args.repeats):
            for renderer in ("auto", "python"):
                per_frame, frames, sim = one_run(plan, cfg, args.layer, renderer, sink.getsockname(), args.time_scale)
                runs[renderer].append(per_frame)
    cur, base = statistics.median(runs["auto"]), statistics.median(runs["python"])
    print(f"twin frame (layer {args.layer}'s weld job, {frames} frames over {sim:.1f} controller s, time scale "
          f"{args.time_scale:g}): "
          f"C++ core {cur * 1e3:.3f} ms CPU per frame; baseline, the NumPy reference renderer and geometry "
          f"{base * 1e3:.3f} ms -> {base / cur:.2f}x; {1.0 / (cur * 30.0):.0f}x real time for the twin alone at "
          f"30 fps (medians of {args.repeats})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
