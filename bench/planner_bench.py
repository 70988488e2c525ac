"""Planner timing: the full 45 deg bent-tube plan with joints (MA2010 IK at 5,457 points, positioner,
camera) against the same plan without kinematics (the closed-form part alone). Medians of 5 runs."""
from __future__ import annotations

import statistics
import time
from pathlib import Path

from arcloop.plan import planner
from arcloop.config.process import load_process

REPO = Path(__file__).resolve().parents[1]


def median_s(f, runs: int = 5) -> float:
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main() -> None:
    part = planner.load_part(REPO / "config" / "parts" / "bent_tube_45.yaml")
    proc = load_process(REPO / "config" / "process" / "er4043_160ipm_hot.yaml")
    full = median_s(lambda: planner.plan_part(part, proc))
    bare = median_s(lambda: planner.plan_part(part, proc, kinematics=False))
    plan = planner.plan_part(part, proc)
    points = plan.q_robot.shape[0] * plan.q_robot.shape[1]
    print(f"planner_bench: bent_tube_45 plan with joints {full * 1e3:8.1f} ms ({full / points * 1e6:.1f} us/point, "
          f"{points} points)   baseline without kinematics {bare * 1e3:8.1f} ms   ratio {full / bare:.1f}")


if __name__ == "__main__":
    main()
