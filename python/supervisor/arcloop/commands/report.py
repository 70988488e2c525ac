"""``arcloop report DIR``: report.json and PNGs from a build's store (any build, any state)."""
from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="the build folder (holds build.sqlite)")
    p.add_argument("--no-plots", action="store_true", help="report.json only")


def run(args: argparse.Namespace) -> int:
    from arcloop.loop.store import StoreError
    from arcloop.loop.report import write_report

    try:
        summary = write_report(args.dir, plots=not args.no_plots)
    except StoreError as e:
        print(f"arcloop report: error: {e}")
        return 2
    print(json.dumps({k: summary[k] for k in ("planned_layers", "completed_layers", "max_rmse_mm", "final_rmse_mm",
                                              "jobs_sent")}))
    return 0
