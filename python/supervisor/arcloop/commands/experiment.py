"""``arcloop experiment paper-cases --out DIR``: the published study's four cases against the twin.

OC, OH, CC, CH on the 45 degree tube (open/closed loop x cold/hot model); writes
``DIR/summary.json`` ({case: {max_rmse_mm, final_rmse_mm, layers}}) and
``DIR/rmse_per_layer.png`` (per-layer RMS error of the four cases, real runs dashed).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=["paper-cases"], help="the experiment")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--layers", type=int, default=105, help="layers to build (default: 105, as the real runs)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the twin (default: 0)")
    p.add_argument("--plant", default=None, help="plant parameters (default: config/twin/plant.yaml)")
    p.add_argument("--cases", default="OC,OH,CC,CH", help="comma-separated subset of OC,OH,CC,CH")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..experiments import CASES, plot_rmse, run_case
    from ..twin.calibrate import SHORT, per_layer_rmse, read_run
    from ..twin.plant import default_plant_params, load_plant_params, write_atomic
    from .twin import _default_data

    if args.layers < 2:
        print("arcloop experiment: error: --layers must be >= 2")
        return 2
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad:
        print(f"arcloop experiment: error: --cases: unknown {bad}, expected some of {list(CASES)}")
        return 2
    params = load_plant_params(args.plant) if args.plant else default_plant_params()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {c: run_case(c, layers=args.layers, params=params, seed=args.seed + i) for i, c in enumerate(cases)}
    summary = {c: r.summary() for c, r in results.items()}
    write_atomic(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    real = {}
    data = _default_data()
    for name, short in SHORT.items():
        f = data / f"{name}.csv"
        if f.is_file():
            real[short] = per_layer_rmse(read_run(f).error)[: args.layers]
    plot_rmse(results, out / "rmse_per_layer.png", real)
    print(f"{'case':5s} {'max RMSE':>9s} {'final RMSE':>11s} {'layers':>7s} {'real final':>11s} {'flagged':>8s}")
    for c, r in results.items():
        s = summary[c]
        rf = f"{real[c][-1]:.2f}" if c in real and real[c].size == args.layers else "-"
        print(f"{c:5s} {s['max_rmse_mm']:9.2f} {s['final_rmse_mm']:11.2f} {s['layers']:7d} {rf:>11s} "
              f"{len(r.flagged_layers):8d}")
    print(f"wrote {out / 'summary.json'} and {out / 'rmse_per_layer.png'}")
    return 0 if np.all([np.isfinite(s["final_rmse_mm"]) for s in summary.values()]) else 1
