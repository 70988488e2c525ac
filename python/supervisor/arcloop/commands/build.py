"""``arcloop build``: one part, layer by layer, closed or open loop, against the twin or a cell.

    arcloop build PART.yaml --cell twin|CELL.yaml --mode open|closed --model cold|hot|PROC.yaml --out DIR
    arcloop build --resume DIR

Exit codes: 0 done (or stopped with Ctrl-C at a layer boundary), 3 paused (the reason is
printed and recorded), 2 bad input.
"""
from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("part", nargs="?", help="the part YAML (config/parts/...)")
    p.add_argument("--cell", default="twin", help="twin (default: start the twin and a daemon) or a cell YAML")
    p.add_argument("--mode", default="closed", choices=["open", "closed"],
                   help="closed: correct each layer from the measured heights; open: the nominal speeds")
    p.add_argument("--model", default="hot", help="cold, hot or a process YAML")
    p.add_argument("--controller", default=None, choices=["arcloop", "lab"],
                   help="closed loop: arcloop (default: the learning controller with its interpass wait, "
                        "docs/control.md) or lab (the study's law: fixed model, unity gain)")
    p.add_argument("--interpass-wait", type=float, default=None, metavar="S",
                   help="controller arcloop: wait S seconds on the controller before every layer but the first "
                        "(default: 60; 0: none)")
    p.add_argument("--out", help="the build folder (build.sqlite, plan, report)")
    p.add_argument("--resume", metavar="DIR", help="continue the build in DIR at its first unfinished layer")
    p.add_argument("--layers", type=int, default=None, help="build only the first N layers (a shortened part)")
    # loop settings: default < process YAML < these options (arcloop.loop.settings)
    p.add_argument("--beta", type=float, default=None,
                   help="smoothness weight of the speed profile (default: the process YAML's, else 0.11, the lab's)")
    p.add_argument("--v-min", type=float, default=None,
                   help="slowest torch speed (mm/s; default: the process YAML's v_min_mm_s)")
    p.add_argument("--v-max", type=float, default=None,
                   help="fastest torch speed (mm/s; default: the process YAML's v_max_mm_s)")
    p.add_argument("--missing-fraction-max", type=float, default=None, metavar="F",
                   help="pause when more of a layer's segments than F have no height (default: 0.25)")
    p.add_argument("--time-scale", type=float, default=20.0, help="twin: controller seconds per wall second")
    p.add_argument("--dwell-speedup", type=float, default=100.0,
                   help="twin: a dwell (a TIMER with the arc off: an interpass wait) runs this many times faster "
                        "than --time-scale (default 100; 1: no faster)")
    p.add_argument("--fps", type=float, default=30.0, help="twin: camera frames per controller second")
    p.add_argument("--seed", type=int, default=0, help="twin: random seed")
    p.add_argument("--twin-renderer", choices=("auto", "core", "python"), default="auto",
                   help="twin: what draws the camera's frames (auto: the C++ core when built; python: the NumPy "
                        "reference, for comparison)")
    p.add_argument("--twin-frame-drop", type=float, default=None, metavar="F",
                   help="twin: the fraction of camera frames not delivered (default: drawn per build, 0.5-2 %%)")
    p.add_argument("--twin-camera-offset", type=float, default=None, metavar="S",
                   help="twin: the camera's stamp minus the controller's time, s (default: drawn per build, "
                        "about 0.057 s; the daemon does not know it)")
    p.add_argument("--twin-camera-errors", choices=("drawn", "none"), default="drawn",
                   help="twin: drawn (the twin's true camera chain differs from the cell YAML's by realistic "
                        "calibration errors, with IR scene effects) or none (the ideal camera); docs/twin.md")
    p.add_argument("--twin-daemon-camera", choices=("configured", "true"), default="configured",
                   help="twin: the camera the daemon measures with: the cell YAML's (default, as on a real cell) or "
                        "the twin's true intrinsics, distortion and hand-eye (a perfect calibration)")
    p.add_argument("--twin-fault", action="append", default=[], metavar="KIND@LAYER",
                   help="twin: make the twin's controller or cell fail once, mid-layer, in this build folder "
                        "(repeatable; kinds: alarm, pendant-hold, estop, state-loss, camera-loss, ftp-refuse)")
    p.add_argument("--dry-run", action="store_true",
                   help="run the same jobs with the arc off (commissioning: motion, camera, the whole loop; "
                        "nothing is welded)")
    live = p.add_argument_group("live view and recording (docs/operator.md; default: the cell config's live section)")
    live.add_argument("--live-port", type=int, default=None, metavar="PORT",
                      help="serve the build to the Foxglove app on ws://HOST:PORT (0: a free port, printed)")
    live.add_argument("--live-host", default=None, metavar="HOST", help="the address the live server binds to")
    live.add_argument("--no-live", action="store_true", help="no live server (DIR/build.mcap is still recorded)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object (the outcome) on stdout")
    p.add_argument("--reweld-aborted", action="store_true",
                   help="with --resume on a real cell: weld a layer whose job was aborted again from its start "
                        "(only after inspecting the part; the twin re-welds without asking)")


def _cell_problems(cell_yaml: str) -> list[str]:
    """A real cell's YAML loads and validates (the connection is tried later, before any job)."""
    from arcloop.config.cell import load_cell_config
    from arcloop.config.schema import ConfigError

    try:
        load_cell_config(cell_yaml)
    except ConfigError as e:
        return [str(e)]
    return []


def _out_problem(out: Path) -> str | None:
    """Why ``out`` cannot be a new build folder (None if it can): checked before anything is planned."""
    import os

    if out.exists() and not out.is_dir():
        return "is a file, expected a folder for the build"
    if (out / "build.sqlite").exists():
        return "holds a build already (continue it with --resume)"
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is a file, expected a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"{parent} is not writable"
    return None


def run(args: argparse.Namespace) -> int:
    import sys

    from arcloop.cli import DEFAULT_CELL_CONFIG

    from arcloop.live.session import LiveOptions
    from arcloop.loop.build import Build, BuildOptions
    from arcloop.loop.cells import TwinOptions
    from arcloop.loop.sequencer import Paused
    from arcloop.loop.store import StoreError

    from arcloop.twin.faults import parse_fault

    if args.live_port is not None and not 0 <= args.live_port <= 65535:
        print(f"arcloop build: error: --live-port: expected 0..65535, got {args.live_port}", file=sys.stderr)
        return 2
    live = LiveOptions(enabled=False if args.no_live else (True if args.live_port is not None else None),
                       host=args.live_host, port=args.live_port)
    try:
        faults = [str(parse_fault(f)) for f in args.twin_fault]
    except ValueError as e:
        print(f"arcloop build: error: --twin-fault: {e}", file=sys.stderr)
        return 2
    if args.resume:
        if faults or args.dry_run:
            print("arcloop build: error: --twin-fault and --dry-run are set when a build starts, not on --resume",
                  file=sys.stderr)
            return 2
        opts = BuildOptions(part="", out=Path(args.resume), reweld_aborted=args.reweld_aborted, live=live)
    else:
        if faults and args.cell != "twin":
            print("arcloop build: error: --twin-fault needs --cell twin", file=sys.stderr)
            return 2
        if not args.part or not args.out:
            print("arcloop build: error: PART and --out are required (or --resume DIR)", file=sys.stderr)
            return 2
        out_problem = _out_problem(Path(args.out))
        if out_problem:
            print(f"arcloop build: error: --out {args.out}: {out_problem}", file=sys.stderr)
            return 2
        if args.layers is not None and args.layers < 1:
            print("arcloop build: error: --layers must be >= 1", file=sys.stderr)
            return 2
        twin = TwinOptions(time_scale=args.time_scale, dwell_speedup=args.dwell_speedup, fps=args.fps, seed=args.seed,
                           config=args.config if args.config != DEFAULT_CELL_CONFIG else None, faults=faults,
                           renderer=args.twin_renderer, frame_drop_fraction=args.twin_frame_drop,
                           camera_time_offset_s=args.twin_camera_offset, camera_errors=args.twin_camera_errors,
                           daemon_camera=args.twin_daemon_camera)
        problems = twin.problems() if args.cell == "twin" else _cell_problems(args.cell)
        if problems:   # checked before planning or starting anything
            for problem in problems:
                print(f"arcloop build: error: {problem}", file=sys.stderr)
            return 2
        opts = BuildOptions(part=args.part, out=Path(args.out), cell=args.cell, model=args.model, layers=args.layers,
                            loop={"mode": args.mode, "controller": args.controller,
                                  "interpass_wait_s": args.interpass_wait, "beta": args.beta, "v_min_mm_s": args.v_min,
                                  "v_max_mm_s": args.v_max, "missing_fraction_max": args.missing_fraction_max},
                            twin=twin,
                            dry_run=args.dry_run, reweld_aborted=args.reweld_aborted, live=live)
    try:
        return Build(opts, resume=bool(args.resume), json_output=args.json).run()
    except StoreError as e:
        print(f"arcloop build: error: {e}", file=sys.stderr)
        return 2
    except Paused as p:
        print(f"arcloop build: paused: {p}", file=sys.stderr)
        return 3
