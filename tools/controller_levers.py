"""What each piece of arcloop's controller is worth, in process (docs/control.md, "In process").

    python tools/controller_levers.py [--seeds 0,1] [--rows default,no_seam_bias,...] [--parts ...]

Each row is one setting (the lab's law, arcloop's default, arcloop with one piece changed), each column
one part and model start; a cell is the median over the seeds of the true final / max RMS error over
layers (mm), with the layers past the stand-off limit summed over the seeds ("so"). The cases are
``arcloop.experiments.controllers.run_inprocess_case``: the real Sequencer and control law against the
twin's plant (its stand-in measurement noise: the seam bias there is exactly the calibrated one, so the
seam-bias row is an upper bound on what the calibration buys; the real loop's is in docs/control.md).
Prints one markdown table.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from arcloop.experiments.controllers import PARTS

#: name -> (controller, ArcloopGains overrides, interpass wait (s) or None for the default)
ROWS: dict[str, tuple[str, dict[str, Any], float | None]] = {
    "lab": ("lab", {}, None),
    "default": ("arcloop", {}, None),
    "no_seam_bias": ("arcloop", {"seam_bias_start_mm": 0.0, "seam_bias_stop_mm": 0.0}, None),
    "gain_1.0": ("arcloop", {"error_gain": 1.0}, None),
    "gain_0.7": ("arcloop", {"error_gain": 0.7}, None),
    "beta_0.03": ("arcloop", {"beta": 0.03}, None),
    "beta_0.11": ("arcloop", {"beta": 0.11}, None),
    "ilc_0.15": ("arcloop", {"ilc_gain": 0.15}, None),
    "no_ilc": ("arcloop", {"ilc": False}, None),
    "no_rls": ("arcloop", {"rls": False}, None),
    "per_direction": ("arcloop", {"per_direction": True}, None),
    "no_wait": ("arcloop", {}, 0.0),
    "previous_default": ("arcloop", {"seam_bias_start_mm": 0.0, "seam_bias_stop_mm": 0.0, "error_gain": 1.0,
                                     "beta": 0.03, "ilc_gain": 0.15}, None),
}


def cell(row: str, part: str, model: str, seeds: list[int]) -> str:
    from arcloop.experiments.controllers import run_inprocess_case

    controller, gains, wait = ROWS[row]
    runs = [run_inprocess_case(controller, part, model, seed=s, gains=dict(gains) or None, wait_s=wait)
            for s in seeds]
    final = float(np.median([r.true_final_rmse_mm for r in runs]))
    worst = float(np.median([r.true_max_rmse_mm for r in runs]))
    so = sum(r.standoff_events for r in runs)
    return f"{final:.2f} / {worst:.2f}" + (f" ({so} so)" if so else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1", help="comma-separated plant seeds (default 0,1)")
    ap.add_argument("--rows", default=",".join(ROWS), help=f"comma-separated subset of {','.join(ROWS)}")
    ap.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated subset of {','.join(PARTS)}")
    args = ap.parse_args(argv)
    rows = [r for r in args.rows.split(",") if r]
    parts = [p for p in args.parts.split(",") if p]
    bad = [r for r in rows if r not in ROWS] + [p for p in parts if p not in PARTS]
    if bad:
        print(f"controller_levers: unknown row or part {bad[0]!r}", file=sys.stderr)
        return 2
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    cols = [(p, m) for p in parts for m in ("cold", "hot")]
    print("| setting | " + " | ".join(f"{p} {m}" for p, m in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for r in rows:
        print(f"| {r} | " + " | ".join(cell(r, p, m, seeds) for p, m in cols) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
