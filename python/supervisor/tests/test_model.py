"""The process model and kinematics bindings from Python: numpy in and out, errors as ValueError,
the robust fit on the real cold calibration checked against SciPy, and `arcloop fit`."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from arcloop import core
from arcloop.config.process import load_process
from conftest import FIXTURES

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
CALIB = FIXTURES / "rpi_bent_tube" / "cold_calibration.csv"


def calibration() -> tuple[np.ndarray, np.ndarray]:
    d = np.loadtxt(CALIB, delimiter=",", skiprows=1)
    return d[:, 0], d[:, 1]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(REPO / "python" / "supervisor"), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "arcloop", *args], capture_output=True, text=True, env=env,
                          cwd=REPO, timeout=60)


def test_height_and_speed_are_vectorised_and_inverse():
    m = core.SpeedHeightModel(-0.37, 1.215)
    v = np.linspace(3, 17, 12).reshape(3, 4)
    h = m.height(v)
    assert h.shape == (3, 4)
    np.testing.assert_allclose(h, np.exp(1.215) * v ** -0.37, rtol=1e-14)
    np.testing.assert_allclose(m.speed(h), v, rtol=1e-12)
    assert isinstance(m.height(5.0), float)
    lo, hi = m.height_bounds(3.0, 17.0)
    assert lo == pytest.approx(m.height(17.0)) and hi == pytest.approx(m.height(3.0))
    assert np.isnan(m.speed(np.array([-1.0, 1.5]))[0])
    with pytest.raises(ValueError, match="must be negative"):
        core.SpeedHeightModel(0.2, 1.0)
    with pytest.raises(ValueError, match="v_max"):
        m.height_bounds(10.0, 5.0)


def test_robust_fit_on_the_real_cold_calibration_matches_scipy_on_the_inliers():
    v, dh = calibration()
    fit = core.SpeedHeightModel.fit(v, dh)
    assert fit.outliers == [0, 17]  # the 4 mm/s -> 4.03 mm outlier and the failed bead 5 mm/s -> 0.16 mm
    keep = np.setdiff1d(np.arange(len(v)), fit.outliers)
    ref = stats.linregress(np.log(v[keep]), np.log(dh[keep]))
    assert fit.a == pytest.approx(ref.slope, rel=1e-12)
    assert fit.b == pytest.approx(ref.intercept, rel=1e-12)
    assert fit.a_stderr == pytest.approx(ref.stderr, rel=1e-10)
    assert fit.b_stderr == pytest.approx(ref.intercept_stderr, rel=1e-10)
    assert fit.r2 == pytest.approx(ref.rvalue ** 2, rel=1e-10)
    # The lab's hand-picked fit (docs/process.md, control law) lies within one standard error.
    assert abs(fit.a - -0.4619) < fit.a_stderr
    assert abs(fit.b - 1.647) < fit.b_stderr
    # Plain least squares is dragged off by the failed bead.
    ols = core.SpeedHeightModel.fit_ols(v, dh)
    ref_all = stats.linregress(np.log(v), np.log(dh))
    assert ols.a == pytest.approx(ref_all.slope, rel=1e-12)
    assert abs(ols.a - -0.4619) > 5 * fit.a_stderr
    sub = core.SpeedHeightModel.fit_ols(v, dh, subset=[1, 2, 3, 4, 5, 6])
    ref_sub = stats.linregress(np.log(v[1:7]), np.log(dh[1:7]))
    assert sub.a == pytest.approx(ref_sub.slope, rel=1e-12)
    with pytest.raises(ValueError, match="row 2"):
        core.SpeedHeightModel.fit(v[:5], np.array([2.0, 1.5, -1.0, 1.2, 1.1]))


def test_process_yamls_reach_the_lab_envelope_at_their_own_speeds():
    hot = load_process(REPO / "config" / "process" / "er4043_160ipm_hot.yaml")
    cold = load_process(REPO / "config" / "process" / "er4043_160ipm_cold.yaml")
    assert hot.model().speed(1.859) == pytest.approx(5.0, abs=0.03)
    assert hot.model().speed(1.486) == pytest.approx(9.15, abs=0.03)
    assert cold.model().speed(1.859) == pytest.approx(9.2, abs=0.05)
    assert cold.model().speed(1.486) == pytest.approx(15.0, abs=0.03)
    assert (hot.v_min_mm_s, hot.v_max_mm_s) == (3.0, 17.0)


def test_fit_cli_prints_one_json_object_and_writes_a_process_yaml(tmp_path):
    out = tmp_path / "proc.yaml"
    r = run_cli("fit", str(CALIB), "--json", "--out", str(out), "--name", "cold_refit")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    for key in ("a", "b", "a_stderr", "b_stderr", "r2", "n_used", "outliers"):
        assert key in data
    assert data["outliers"] == [0, 17] and data["n_used"] == 16
    proc = load_process(out)
    assert proc.name == "cold_refit" and proc.a == pytest.approx(data["a"]) and proc.outliers == [0, 17]
    assert (proc.v_min_mm_s, proc.v_max_mm_s) == (4.0, 20.0)
    r = run_cli("fit", str(CALIB))
    assert r.returncode == 0 and "rejected rows" in r.stdout


def test_fit_cli_names_the_bad_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("torch_speed_mm_s,bead_height_mm\n4,2.5\n6,abc\n8,2.0\n")
    r = run_cli("fit", str(bad))
    assert r.returncode != 0
    assert "line 3" in r.stderr


# ---- kinematics bindings ------------------------------------------------------------------

@pytest.fixture(scope="module")
def cell():
    return core.CellModel.from_urdf_file(str(REPO / "urdf" / "cell.urdf"))


def test_forward_kinematics_shapes_and_machine_names(cell):
    assert cell.has("ma2010") and cell.has(core.Machine.D500B)
    assert cell.num_joints("d500b") == 2
    X = core.forward_kinematics(cell, "ma2010", np.zeros(6))
    assert X.shape == (4, 4)
    np.testing.assert_allclose(X[:3, 3], [1802.0, 0.0, 1004.37], atol=1e-9)
    Xs = core.forward_kinematics(cell, core.Machine.MA1440, np.zeros((5, 6)), frame="flange")
    assert Xs.shape == (5, 4, 4)
    np.testing.assert_allclose(Xs[0, :3, 3], [2700 - 895, -340, 894], atol=1e-9)
    lim = cell.limits("ma2010")
    assert lim["lower"][1] == pytest.approx(-1.8326) and math.isinf(cell.limits("d500b")["upper"][1])
    with pytest.raises(ValueError, match="expected 6"):
        core.forward_kinematics(cell, "ma2010", np.zeros(5))
    with pytest.raises(ValueError, match="unknown machine"):
        core.forward_kinematics(cell, "kuka", np.zeros(6))


def test_inverse_kinematics_and_pulses_round_trip(cell):
    rng = np.random.default_rng(3)
    q = np.array([0.4, 0.5, -0.2, 0.3, -1.6, 0.2])
    X = core.forward_kinematics(cell, "ma2010", q)
    q2, info = core.inverse_kinematics(cell, "ma2010", X, q + rng.uniform(-0.05, 0.05, 6))
    assert info["status"] == "solved"
    np.testing.assert_allclose(core.forward_kinematics(cell, "ma2010", q2)[:3, 3], X[:3, 3], atol=1e-6)
    p = core.joints_to_pulses(cell, "ma2010", np.vstack([q, q2]))
    assert p.shape == (2, 6) and p.dtype.kind == "i"
    assert p[0, 0] == round(math.degrees(0.4) * 1341.380)
    back = core.pulses_to_joints(cell, "ma2010", p[0])
    assert np.all(np.abs(back - q) <= 0.5 / cell.pulses_per_degree("ma2010") * math.pi / 180 + 1e-15)
    qp, pinfo = core.positioner_ik(cell, np.array([0.2, 0.1, 0.97]), np.zeros(2))
    n = np.array([0.2, 0.1, 0.97]) / np.linalg.norm([0.2, 0.1, 0.97])
    up = core.forward_kinematics(cell, "d500b", qp)[:3, :3] @ n
    assert pinfo["status"] == "solved" and up[2] == pytest.approx(1.0, abs=1e-12)
