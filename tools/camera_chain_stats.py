"""The camera chain's emergent measurement statistics against the target (docs/twin.md, "The camera chain").

    python tools/camera_chain_stats.py BUILD_DIR [BUILD_DIR ...]

For each twin build folder: measured heights minus the plant's true surface, per layer after the base
(arcloop.twin.measurement_stats). The target is the plant's stand-in noise model (config/twin/plant.yaml
``measurement``, fitted to the real builds): its parameters, and what the same estimator reads from
``Plant.measure`` draws on the builds' own true surfaces (an independent check that the estimator
recovers the parameters). Prints one table (markdown); exit 2 on a folder that is not a twin build.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

KEYS = ("layer_sigma_mm", "smooth_sigma_mm", "white_sigma_mm", "start_bias_mm", "stop_bias_mm", "lag_mm",
        "offset_mean_mm")


def _standin(build: Path, repeats: int = 20) -> dict[str, float]:
    """The estimator on Plant.measure draws (the stand-in noise) over the build's true surfaces."""
    from arcloop.loop.report import true_heights
    from arcloop.loop.store import BuildStore
    from arcloop.plan.plan import Plan
    from arcloop.twin.measurement_stats import measurement_statistics
    from arcloop.twin.plant import Plant, default_plant_params

    plan = Plan.load(build / "plan.npz")
    store = BuildStore.open(build / "build.sqlite", readonly=True)
    try:
        truth = {k: v for k, v in true_heights(store).items() if k >= 1}
    finally:
        store.close()
    pts = np.asarray(plan.path_xy, float)
    seg = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    params = default_plant_params()
    layers = sorted(truth)
    out: dict[str, list[float]] = {k: [] for k in KEYS}
    for r in range(repeats):
        plant = Plant(params, plan.n_segments, seg, seed=1000 + r)
        rows = []
        for i in layers:
            plant.set_surface(truth[i])
            d = int(plan.directions[i])
            # measure() reads the sampled surface (flat within a segment) with the lag; the seam biases and noise
            rows.append(plant.measure(direction=d))
        st = measurement_statistics(np.vstack(rows), np.vstack([truth[i] for i in layers]),
                                    np.array([int(plan.directions[i]) for i in layers]), seg).to_dict()
        for k in KEYS:
            out[k].append(st[k])
    return {k: float(np.median(v)) for k, v in out.items()}


def main(argv: list[str]) -> int:
    from arcloop.twin.measurement_stats import build_measurement_statistics
    from arcloop.twin.plant import default_plant_params

    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    m = default_plant_params().measurement
    target = {"layer_sigma_mm": m.layer_sigma_mm, "smooth_sigma_mm": m.smooth_sigma_mm,
              "white_sigma_mm": m.white_sigma_mm, "start_bias_mm": m.start_bias_mm, "stop_bias_mm": m.stop_bias_mm,
              "lag_mm": m.lag_mm, "offset_mean_mm": 0.0}
    cols = [("target (plant.yaml)", target)]
    try:
        cols.append(("stand-in through the estimator", _standin(Path(argv[0]))))
        for b in argv:
            cols.append((f"twin {Path(b).name}", build_measurement_statistics(b).to_dict()))
    except (OSError, ValueError) as e:
        print(f"camera_chain_stats: error: {e}", file=sys.stderr)
        return 2
    print("| statistic (mm) | " + " | ".join(c for c, _ in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for k in KEYS:
        print(f"| {k[:-3]} | " + " | ".join(f"{c[k]:.3f}" for _, c in cols) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
