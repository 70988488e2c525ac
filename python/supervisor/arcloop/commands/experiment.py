"""``arcloop experiment paper-cases --out DIR``: the published study's four cases against the twin.

OC, OH, CC, CH on the 45 degree tube (open/closed loop x cold/hot model). By default each case is
a real build, the same loop as ``arcloop build PART --cell twin`` (daemon, twin cell, supervisor
over Zenoh and the DX200 protocols), in ``DIR/<case>/`` (build.sqlite, report.json, ...); with
``--in-process`` the plant, planner and optimizer are driven directly (fast, no daemon). Writes
``DIR/summary.json`` ({case: {max_rmse_mm, final_rmse_mm, layers}}, from each case's report.json
in the real loop; a paused case also has "paused": the reason) and ``DIR/rmse_per_layer.png``
(per-layer RMS error of the four cases, real runs dashed).

Exit codes: 0 every case ran (a paused case counts: its layers so far are recorded), 1 a case
failed, 2 bad input.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=["paper-cases", "controllers"],
                   help="the experiment: paper-cases (the study's four cases) or controllers (lab against arcloop, "
                        "arcloop.commands.experiment_controllers)")
    p.add_argument("--out", required=True, help="output folder (one build folder per case in the real loop)")
    p.add_argument("--part", default=None,
                   help="the part YAML (default: config/parts/bent_tube_45_lab_seam.yaml, the 45 degree tube with "
                        "the seam where the lab had it)")
    p.add_argument("--layers", type=int, default=None,
                   help="a shortened part: the first N layers (real loop: of the build, base layers included, as "
                        "`arcloop build --layers`; --in-process: angled layers). Default: the whole part")
    p.add_argument("--time-scale", type=float, default=100.0,
                   help="real loop: controller seconds per wall second of the twin (default: 100, as `arcloop demo`)")
    p.add_argument("--through-standoff", action="store_true",
                   help="real loop: a layer past the stand-off limit is recorded and the build goes on (as the real "
                        "open-loop run did) instead of pausing (default: pause, as `arcloop build` does)")
    p.add_argument("--missing-fraction-max", type=float, default=0.25,
                   help="real loop: pause a case when more of a layer's segments than this have no height "
                        "(default: 0.25, as `arcloop build`)")
    p.add_argument("--in-process", action="store_true",
                   help="drive the plant, planner and optimizer in this process (no daemon, no camera; ~1 s a case)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the twin; case k uses seed + k (default: 0)")
    p.add_argument("--plant", default=None, help="--in-process: plant parameters (default: config/twin/plant.yaml)")
    p.add_argument("--cases", default="OC,OH,CC,CH", help="paper-cases: comma-separated subset of OC,OH,CC,CH")
    c = p.add_argument_group("controllers")
    c.add_argument("--seeds", default="0", help="controllers: comma-separated twin seeds (default: 0)")
    c.add_argument("--controllers", default="lab,arcloop", help="controllers: subset of lab,arcloop")
    c.add_argument("--parts", default="bent_tube_45,bent_tube_45_lab_seam,bent_tube_90",
                   help="controllers: subset of bent_tube_45,bent_tube_45_lab_seam,bent_tube_90")
    c.add_argument("--models", default="cold,hot", help="controllers: subset of cold,hot (the model start)")
    c.add_argument("--robustness", action="store_true",
                   help="controllers: also the robustness runs (wrong model, dropped frames, camera clock offset)")
    c.add_argument("--robustness-part", default="bent_tube_45", help="controllers: the part of the robustness runs")
    c.add_argument("--resumes", type=int, default=2,
                   help="controllers, real loop: resume a build paused on layers without heights (a twin starved "
                        "of CPU) up to this many times (default: 2; 0: never)")
    c.add_argument("--jobs", type=int, default=2, help="controllers, real loop: builds at a time (default: 2)")


def _fmt(x: float | None, width: int) -> str:
    return f"{x:{width}.2f}" if x is not None and math.isfinite(x) else f"{'-':>{width}s}"


def run(args: argparse.Namespace) -> int:
    import logging

    if args.name == "controllers":
        from arcloop.commands.experiment_controllers import run as run_controllers

        return run_controllers(args)

    from arcloop.experiments.paper_cases import CASES, default_part, planned_tube, plot_rmse, run_case, run_case_build
    from arcloop.twin.calibrate import SHORT, per_layer_rmse, read_run
    from arcloop.twin.plant import default_plant_params, load_plant_params, write_atomic
    from arcloop.util.paths import REAL_RUNS_DIR

    log = logging.getLogger("arcloop.experiments")
    min_layers = 2
    if args.layers is not None and args.layers < min_layers:
        print(f"arcloop experiment: error: --layers must be >= {min_layers}")
        return 2
    if not 0.0 <= args.missing_fraction_max <= 1.0:
        print("arcloop experiment: error: --missing-fraction-max must be within [0, 1]")
        return 2
    if args.time_scale <= 0:
        print("arcloop experiment: error: --time-scale must be > 0")
        return 2
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad or not cases:
        print(f"arcloop experiment: error: --cases: unknown {bad}, expected some of {list(CASES)}")
        return 2
    if args.plant and not args.in_process:
        print("arcloop experiment: error: --plant applies to --in-process only (the twin cell of the real loop "
              "uses config/twin/plant.yaml)")
        return 2
    part = Path(args.part) if args.part else default_part()
    if not part.is_file():
        print(f"arcloop experiment: error: --part: {part}: no such file")
        return 2
    out = Path(args.out)
    if not args.in_process:
        taken = [c for c in cases if (out / c / "build.sqlite").exists()]
        if taken:
            print(f"arcloop experiment: error: {out} already holds builds of {taken}: choose a new --out")
            return 2
    out.mkdir(parents=True, exist_ok=True)

    if args.in_process:
        params = load_plant_params(args.plant) if args.plant else default_plant_params()
        plan = planned_tube(105 if args.layers is None else args.layers, part)   # default: as the real runs
        results = {c: run_case(c, layers=plan.layers, params=params, seed=args.seed + i, plan=plan)
                   for i, c in enumerate(cases)}
        label = "twin (in-process)"
    else:
        results = {}
        for i, c in enumerate(cases):
            log.info("case %s (%d of %d)", c, i + 1, len(cases))
            results[c] = run_case_build(c, out / c, part=part, layers=args.layers, time_scale=args.time_scale,
                                        seed=args.seed + i, pause_on_standoff=not args.through_standoff,
                                        missing_fraction_max=args.missing_fraction_max)
        label = "twin (arcloop build)"
    summary = {c: r.summary() for c, r in results.items()}
    write_atomic(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())

    real = {}
    data = REAL_RUNS_DIR
    n_angled = max((r.rmse_mm.size for r in results.values()), default=0)
    for name, short in SHORT.items():
        f = data / f"{name}.csv"
        if f.is_file():
            real[short] = per_layer_rmse(read_run(f).error)[: max(n_angled, 1)]
    plot_rmse(results, out / "rmse_per_layer.png", real, label=label)

    # the real run's RMS error at the case's last angled layer (the real runs have 105)
    true_cols = not args.in_process   # a twin build's report carries the plant's true figures
    print(f"{'case':5s} {'max RMSE':>9s} {'final RMSE':>11s} "
          + (f"{'true max':>9s} {'true final':>11s} " if true_cols else "")
          + f"{'layers':>7s} {'real same layer':>16s}  note")
    for c, r in results.items():
        s = summary[c]
        rf = real[c][min(r.rmse_mm.size, real[c].size) - 1] if c in real and r.rmse_mm.size else None
        if args.in_process:
            note = f"{len(r.flagged_layers)} layers past the stand-off limit" if r.flagged_layers else ""
        else:
            notes = [f"paused: {s['paused']}" if "paused" in s else f"FAILED: {s['failed']}" if "failed" in s
                     else ""]
            if r.standoff_layers:
                notes.append(f"{len(r.standoff_layers)} layers past the stand-off limit (first: build layer "
                             f"{r.standoff_layers[0]})")
            note = "; ".join(n for n in notes if n) + f"  [{r.out}]"
        true = (f"{_fmt(s.get('true_max_rmse_mm'), 9)} {_fmt(s.get('true_final_rmse_mm'), 11)} "
                if true_cols else "")
        print(f"{c:5s} {_fmt(s['max_rmse_mm'], 9)} {_fmt(s['final_rmse_mm'], 11)} {true}{s['layers']:7d} "
              f"{_fmt(rf, 16)}  {note}")
    print(f"wrote {out / 'summary.json'} and {out / 'rmse_per_layer.png'}")
    if any("failed" in s for s in summary.values()):
        return 1
    ok = all(s["final_rmse_mm"] is not None and math.isfinite(s["final_rmse_mm"]) for s in summary.values()
             if "paused" not in s)
    return 0 if ok else 1
