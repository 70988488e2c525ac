"""``arcloop demo``: what ``make demo`` runs.

A closed-loop, hot-model build of the 45 degree bent tube (``config/parts/bent_tube_45.yaml``,
107 layers) against the twin, through the real processes (daemon, twin cell, supervisor over
Zenoh and the DX200 protocols), then the report; it prints where the files are, the figures,
and the twin's speed-up over real time.
"""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/demo", help="output folder (replaced if it holds an earlier demo)")
    p.add_argument("--mode", default="closed", choices=["open", "closed"],
                   help="closed: correct each layer from the measured heights; open: the nominal speeds")
    p.add_argument("--part", default="bent_tube_45_lab_seam.yaml",
                   help="a part of config/parts/ (default: the 45 degree tube with the lab's seam on the thin side)")
    p.add_argument("--layers", type=int, default=None, help="a shortened part: only the first N layers")
    p.add_argument("--time-scale", type=float, default=100.0,
                   help="upper bound of the twin's speed-up (the camera sets the actual pace)")


def run(args: argparse.Namespace) -> int:
    from arcloop.loop.build import Build, BuildOptions
    from arcloop.loop.cells import TwinOptions
    from arcloop.loop.sequencer import Paused
    from arcloop.util.paths import CONFIG_DIR

    out = Path(args.out)
    if (out / "build.sqlite").exists():
        shutil.rmtree(out)
    part = CONFIG_DIR / "parts" / args.part
    print(f"arcloop demo: {args.mode}-loop build of {part.name} with the hot model against the twin -> {out}/")
    t0 = time.monotonic()
    try:
        rc = Build(BuildOptions(part=str(part), out=out, cell="twin", model="hot", layers=args.layers,
                                loop={"mode": args.mode}, twin=TwinOptions(time_scale=args.time_scale)),
                   resume=False).run()
    except Paused as p:
        print(f"arcloop demo: the build did not start: {p}")
        return 3
    wall = time.monotonic() - t0
    report = json.loads((out / "report.json").read_text())
    print()
    print(f"  layers built        {report['completed_layers']} of {report['planned_layers']}")
    print(f"  final-layer RMSE    {report['final_rmse_mm']:.3f} mm   (max over layers {report['max_rmse_mm']:.3f} mm)"
          "   measured by the camera chain")
    if report.get("true_final_rmse_mm") is not None:
        print(f"  true final RMSE     {report['true_final_rmse_mm']:.3f} mm   (max over layers "
              f"{report['true_max_rmse_mm']:.3f} mm)   the twin's part against the plan")
    print(f"  jobs sent           {report['jobs_sent']}   frames processed {report['frames_processed']}")
    sp = report.get("speedup_over_real_time")
    print(f"  wall time           {wall:.0f} s   twin speed-up over real time {sp:.0f}x" if sp else
          f"  wall time           {wall:.0f} s")
    print(f"  build store         {out / 'build.sqlite'}")
    print(f"  report              {out / 'report.json'}")
    for png in report.get("plots", []):
        print(f"  plot                {out / png}")
    print(f"  logs                {out / 'run'}/arcloopd.log, twin.log")
    return rc
