"""``arcloop report DIR``: report.json and PNGs from a build's store (any build, any state)."""
from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="the build folder (holds build.sqlite)")
    p.add_argument("--no-plots", action="store_true", help="report.json only")
    p.add_argument("--tolerance-mm", type=float, default=0.5,
                   help="the accepted RMS height error per layer (mm), drawn on the RMS plot")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object (the summary) on stdout")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write report.json and the plots here (default: the build folder; give one for a build "
                        "on read-only media)")


def run(args: argparse.Namespace) -> int:
    from arcloop.loop.store import StoreError
    from arcloop.loop.report import write_report
    from arcloop.util.console import print_summary

    if not args.tolerance_mm > 0:
        print(f"arcloop report: error: --tolerance-mm: expected > 0, got {args.tolerance_mm}", file=sys.stderr)
        return 2
    import os
    from pathlib import Path

    out = Path(args.out) if args.out else Path(args.dir)
    if args.out:
        if out.exists() and not out.is_dir():
            print(f"arcloop report: error: --out {out}: is a file, expected a folder", file=sys.stderr)
            return 2
        out.mkdir(parents=True, exist_ok=True)
    if out.is_dir() and not os.access(out, os.W_OK):
        print(f"arcloop report: error: {out}: not writable (read-only media?): give --out DIR for the report",
              file=sys.stderr)
        return 2
    try:
        summary = write_report(args.dir, plots=not args.no_plots, tolerance_mm=args.tolerance_mm, out_dir=out)
    except StoreError as e:
        print(f"arcloop report: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:   # the folder went read-only or full while writing
        print(f"arcloop report: error: {out}: cannot write the report: {e.strerror}", file=sys.stderr)
        return 2
    brief = {k: summary.get(k) for k in ("planned_layers", "completed_layers", "max_rmse_mm", "final_rmse_mm",
                                         "true_max_rmse_mm", "true_final_rmse_mm", "jobs_sent", "mode", "model", "tolerance_mm",
                                         "layers_over_tolerance")}
    if args.json:
        print(json.dumps({**brief, "report": str(out / "report.json"), "plots": summary.get("plots", [])}))
        return 0
    print_summary(f"report of {args.dir}", {**brief, "report": str(out / "report.json"),
                                              "plots": ", ".join(summary.get("plots", [])) or None})
    return 0
