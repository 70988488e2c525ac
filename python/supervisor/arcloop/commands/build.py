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
    p.add_argument("--mode", default="closed", choices=["open", "closed"])
    p.add_argument("--model", default="hot", help="cold, hot or a process YAML")
    p.add_argument("--out", help="the build folder (build.sqlite, plan, report)")
    p.add_argument("--resume", metavar="DIR", help="continue the build in DIR at its first unfinished layer")
    p.add_argument("--layers", type=int, default=None, help="build only the first N layers (a shortened part)")
    p.add_argument("--beta", type=float, default=0.11, help="smoothness weight of the speed profile (lab: 0.11)")
    p.add_argument("--v-min", type=float, default=3.0, help="slowest torch speed (mm/s)")
    p.add_argument("--v-max", type=float, default=17.0, help="fastest torch speed (mm/s)")
    p.add_argument("--time-scale", type=float, default=20.0, help="twin: controller seconds per wall second")
    p.add_argument("--fps", type=float, default=30.0, help="twin: camera frames per controller second")
    p.add_argument("--seed", type=int, default=0, help="twin: random seed")


def run(args: argparse.Namespace) -> int:
    import sys

    from arcloop.loop.build import Build, BuildOptions
    from arcloop.loop.store import StoreError
    from arcloop.loop.sequencer import Paused

    if args.resume:
        out = Path(args.resume)
        opts = BuildOptions(part="", cell="", mode="", model="", out=out)
    else:
        if not args.part or not args.out:
            print("arcloop build: error: PART and --out are required (or --resume DIR)", file=sys.stderr)
            return 2
        if args.layers is not None and args.layers < 1:
            print("arcloop build: error: --layers must be >= 1", file=sys.stderr)
            return 2
        opts = BuildOptions(part=args.part, cell=args.cell, mode=args.mode, model=args.model, out=Path(args.out),
                            layers=args.layers, beta=args.beta, v_min=args.v_min, v_max=args.v_max,
                            time_scale=args.time_scale, fps=args.fps, seed=args.seed)
    try:
        return Build(opts, resume=bool(args.resume)).run()
    except StoreError as e:
        print(f"arcloop build: error: {e}", file=sys.stderr)
        return 2
    except Paused as p:
        print(f"arcloop build: paused: {p}", file=sys.stderr)
        return 3
