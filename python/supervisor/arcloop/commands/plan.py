"""``arcloop plan PART.yaml --process PROC.yaml --out DIR``: plan every layer of a part.

Writes DIR/plan.npz (the full plan, ``arcloop.plan.plan.Plan.load``), DIR/plan.csv (one row per layer
and path point) and DIR/summary.json; ``--plot`` adds DIR/heights.png.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("part", metavar="PART.yaml", help="part config (config/parts/*.yaml)")
    p.add_argument("--process", required=True, metavar="PROC.yaml", help="process model (config/process/*.yaml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--urdf", default=None, help="cell URDF (default: the cell config's urdf, urdf/cell.urdf)")
    p.add_argument("--no-kinematics", action="store_true", help="skip the joint solutions (heights and speeds only)")
    p.add_argument("--json", action="store_true", help="print the summary as exactly one JSON object")
    p.add_argument("--plot", action="store_true", help="also write DIR/heights.png")


def plot_plan(plan, path: Path) -> Path:
    """A PNG a person can read: the part's side view, heights per layer, and one layer's speeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2), gridspec_kw={"width_ratios": [1.25, 1, 1]})
    ax = axes[0]
    cmap = plt.get_cmap("viridis")
    L = plan.n_layers
    step = max(1, L // 60)
    for i in range(0, L, step):
        p = plan.p_P[i]
        ax.plot(p[:, 0], p[:, 2], color=cmap(i / max(1, L - 1)), lw=1.0)
    ax.plot(*plan.axis_point_P[[0, 2]], "r+", ms=12, mew=2)
    ax.annotate(f"rotation axis\n(POR {plan.point_of_rotation_mm:.1f} mm)", plan.axis_point_P[[0, 2]],
                textcoords="offset points", xytext=(8, 8), color="r", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x in part frame (mm)")
    ax.set_ylabel("z in part frame (mm)")
    ax.set_title(f"{plan.part_name}: layers seen from the side (every {step})")
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, L - 1))
    fig.colorbar(sm, ax=ax, label="layer", fraction=0.04)

    ax = axes[1]
    layers = np.arange(L)
    ax.plot(layers, plan.h_d.max(axis=1), label="outer side (max)", color="tab:red")
    ax.plot(layers, plan.h_d.mean(axis=1), label="mean", color="k", lw=1)
    ax.plot(layers, plan.h_d.min(axis=1), label="inner side (min)", color="tab:blue")
    ax.set_xlabel("layer")
    ax.set_ylabel("desired height h_d above the table (mm, flattened)")
    ax.set_title(f"heights: {plan.n_angled_layers} angled layers of {math.degrees(plan.layer_angle_rad):.5f} deg")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")

    ax = axes[2]
    i = 1 if L > 1 else 0
    seg = np.arange(plan.n_segments)
    ax.plot(seg, plan.v_nom[i], "o-", ms=3, color="tab:green", label="v_nom (mm/s)")
    ax.set_xlabel("segment")
    ax.set_ylabel("nominal speed v_nom (mm/s)", color="tab:green")
    ax2 = ax.twinx()
    ax2.plot(seg, plan.dh_nom[i], "s-", ms=2, color="tab:purple", label="dh_nom (mm)")
    ax2.set_ylabel("nominal increment dh_nom (mm)", color="tab:purple")
    ax.set_title(f"layer {i} around the path ({plan.process_name})")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def run(args: argparse.Namespace) -> int:
    from arcloop.util import atomic
    from arcloop.plan import planner
    from arcloop.config import process
    from arcloop.config.schema import ConfigError

    part = planner.load_part(args.part)
    proc = process.load_process(args.process)
    urdf = args.urdf
    if urdf is None and not args.no_kinematics:
        try:
            from arcloop.config.cell import load_cell_config

            urdf = load_cell_config(args.config).urdf if Path(args.config).exists() else None
        except ConfigError:
            urdf = None
    try:
        plan = planner.plan_part(part, proc, cell_urdf=urdf, kinematics=False if args.no_kinematics else None)
    except ConfigError as e:
        raise ConfigError(f"{args.part} with {args.process}: {e}") from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plan.save(out / "plan.npz")
    plan.write_csv(out / "plan.csv")
    summary = plan.summary()
    summary["files"] = {"plan": str(out / "plan.npz"), "csv": str(out / "plan.csv")}
    if args.plot:
        summary["files"]["plot"] = str(plot_plan(plan, out / "heights.png"))
    problems = plan.problems(limit=20)
    summary["problems"] = problems
    atomic.write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary))
        return 0
    s = summary
    print(f"{s['part']} with {s['process']}: {s['layers']} layers ({s['base_layers']} base + {s['angled_layers']} "
          f"angled) x {s['segments_per_layer']} segments")
    print(f"  layer angle {s['layer_angle_deg']:.5f} deg, point of rotation {s['point_of_rotation_mm']:.3f} mm, "
          f"final angle {s['final_angle_deg']:.2f} deg")
    print(f"  envelope dh {s['dh_min_mm']:.3f}..{s['dh_max_mm']:.3f} mm ({s['envelope']}); "
          f"v_nom {s['v_nom_min_mm_s']:.2f}..{s['v_nom_max_mm_s']:.2f} mm/s")
    if s["kinematics"]:
        print(f"  kinematics: {s['unreachable_points']} unreachable points, {s['outside_limits_points']} outside "
              f"joint limits, {s['positioner_failures']} positioner failures, {s['too_fast_segments']} segments "
              f"too fast; deposition direction within {s['max_gravity_error_deg']:.2g} deg of gravity")
    for line in problems:
        print(f"  warning: {line}")
    print(f"  wrote {out / 'plan.npz'}, {out / 'plan.csv'}" + (f", {s['files']['plot']}" if args.plot else ""))
    return 0
