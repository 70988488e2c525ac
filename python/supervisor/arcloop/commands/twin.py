"""``arcloop twin calibrate``: fit the twin's deposition plant to the real builds.

Writes ``config/twin/plant.yaml`` (atomically) and prints the fit quality against the real
runs and a cross-validation (fit on two builds, predict the third's per-layer RMS error).
"""
from __future__ import annotations

import argparse
from pathlib import Path


def _default_data() -> Path:
    from ..paths import REPO

    for p in (REPO.parent / "shared" / "data" / "rpi_bent_tube", REPO / "../shared/data/rpi_bent_tube"):
        if p.is_dir():
            return p.resolve()
    return REPO / "python" / "supervisor" / "tests" / "fixtures" / "rpi_bent_tube"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=["calibrate"], help="calibrate: fit config/twin/plant.yaml to the real builds")
    p.add_argument("--data", default=None, help="folder with the rpi_bent_tube CSVs (default: ../shared/data/rpi_bent_tube)")
    p.add_argument("--out", default=None, help="plant parameters to write (default: config/twin/plant.yaml)")
    p.add_argument("--window", type=int, default=15, help="layers per windowed replay (default: 15)")
    p.add_argument("--max-evals", type=int, default=400, help="least-squares evaluations per fit (default: 400)")
    p.add_argument("--no-cross-validation", action="store_true", help="skip the leave-one-build-out check")


def run(args: argparse.Namespace) -> int:
    import yaml

    from .. import schema
    from ..paths import CONFIG_DIR
    from ..twin.calibrate import calibrate
    from ..twin.plant import write_atomic

    data = Path(args.data) if args.data else _default_data()
    if not data.is_dir():
        print(f"arcloop twin calibrate: error: {data}: no such folder (expected the rpi_bent_tube CSVs)")
        return 2
    try:
        params, _ = calibrate(data, window=args.window, cross_validate=not args.no_cross_validation,
                              max_nfev=args.max_evals)
    except ValueError as e:
        print(f"arcloop twin calibrate: error: {e}")
        return 2
    out = Path(args.out) if args.out else CONFIG_DIR / "twin" / "plant.yaml"
    header = ("# The twin's deposition plant, fitted by `arcloop twin calibrate` on the real bent-tube builds\n"
              f"# ({data.name}: open_loop_hot_model, closed_loop_cold_model, closed_loop_hot_model,\n"
              "# cold_calibration). Keys: see arcloop/twin/plant.py PlantParams. Regenerate, do not edit.\n")
    write_atomic(out, (header + yaml.safe_dump(schema.to_dict(params), sort_keys=False)).encode())
    print(f"wrote {out}")
    return 0
