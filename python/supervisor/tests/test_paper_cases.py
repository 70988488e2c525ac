"""The published study's four cases against the calibrated twin: the character of the real runs
and their figures (DESIGN.md section 6: OH final 10.55 mm, CC 1.18 mm, CH 0.57 mm)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from arcloop.cli import main
from arcloop.experiments import CASES, nominal_tube_plan, run_case, solve_speeds
from arcloop.twin.calibrate import per_layer_rmse, read_run
from arcloop.twin.plant import COLD, HOT

FIX = Path(__file__).parent / "fixtures" / "rpi_bent_tube"
REAL = {"OH": 10.55, "CC": 1.18, "CH": 0.57}


@pytest.fixture(scope="module")
def full():
    """All four cases on the full 105-layer tube (about 3 s)."""
    return {c: run_case(c, layers=105, seed=i) for i, c in enumerate(CASES)}


def test_nominal_plan_matches_the_lab_geometry():
    plan = nominal_tube_plan(10)
    assert np.degrees(plan.theta_rad) == pytest.approx(0.42743, abs=1e-4)
    assert plan.dh_nom.max() == pytest.approx(1.859, abs=2e-3) and plan.dh_nom.min() == pytest.approx(1.486, abs=2e-3)
    # the same plan as the real open-loop build: its speeds are f_hot^-1(dh_nom)
    oh = read_run(FIX / "open_loop_hot_model.csv")
    real_dh = HOT.dh(oh.speed[0])
    assert np.abs(np.sort(real_dh) - np.sort(plan.dh_nom)).max() < 0.01


def test_speed_solver_stand_in_against_closed_form():
    """Unconstrained, no smoothing: the solution is the model's inverse."""
    target = np.linspace(1.5, 1.9, 48)
    v, ok = solve_speeds(target, COLD, 0.5, 50.0, 0.0, np.full(48, 8.0))
    assert ok
    np.testing.assert_allclose(v, COLD.speed(target), rtol=1e-4)
    v2, _ = solve_speeds(target, COLD, 3.0, 17.0, 0.11, COLD.speed(target))
    assert np.all(v2 >= 3.0) and np.all(v2 <= 17.0)


def test_four_cases_have_the_real_runs_character(full):
    r = {c: full[c].rmse_mm for c in CASES}
    # open loop grows: cold model to tens of mm, hot model slower
    assert r["OC"][-1] > 20.0 and r["OC"][-1] > 2 * r["OH"][-1]
    assert r["OC"][-1] > r["OC"][50] > r["OC"][10]
    assert r["OH"][-1] > r["OH"][50] > r["OH"][10]
    # closed loop stays bounded near 1 mm, and does not grow over the second half
    for c in ("CC", "CH"):
        assert r[c][20:].max() < 2.5
        assert r[c][-20:].mean() < 1.6
        # the part still heats up, so the cold-model mismatch grows a little (the real CC run: 1.05 -> 1.15 mm)
        assert r[c][-20:].mean() < r[c][40:60].mean() + 0.6
    # the hot model is the better model in closed loop too
    assert r["CH"][-20:].mean() < r["CC"][-20:].mean()
    # the open-loop part falls short and leaves the shielding gas: layers flagged
    assert full["OC"].flagged_layers and not full["CH"].flagged_layers


def test_real_figures(full):
    """Final-layer RMS error against the real runs' figures (DESIGN.md section 6)."""
    assert full["OH"].rmse_mm[-1] == pytest.approx(REAL["OH"], rel=0.25)
    assert full["CC"].rmse_mm[-1] == pytest.approx(REAL["CC"], abs=0.5)
    assert full["CH"].rmse_mm[-1] == pytest.approx(REAL["CH"], abs=0.5)
    # and the fixtures are the real runs these figures come from
    for name, short in (("open_loop_hot_model", "OH"), ("closed_loop_cold_model", "CC"),
                        ("closed_loop_hot_model", "CH")):
        assert per_layer_rmse(read_run(FIX / f"{name}.csv").error)[-1] == pytest.approx(REAL[short], abs=0.01)


def test_paper_cases_command_writes_summary_and_plot(tmp_path):
    out = tmp_path / "pc"
    assert main(["experiment", "paper-cases", "--out", str(out), "--layers", "12"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == set(CASES)
    for c, s in summary.items():
        assert set(s) == {"max_rmse_mm", "final_rmse_mm", "layers"} and s["layers"] == 12
        assert s["max_rmse_mm"] >= s["final_rmse_mm"] > 0
    png = (out / "rmse_per_layer.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert main(["experiment", "paper-cases", "--out", str(out), "--cases", "XX"]) == 2
