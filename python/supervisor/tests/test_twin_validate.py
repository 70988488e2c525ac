"""The plant's thermal law without a hand cap, and the leave-one-run-out validation (arcloop.twin.validate)."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arcloop.twin import calibrate as cal
from arcloop.twin import validate as val
from arcloop.twin.plant import MeasurementNoise, Plant, PlantParams, hotness_of, steady_hotness

FIX = Path(__file__).resolve().parents[3] / "fixtures" / "rpi_bent_tube"
REPO = FIX.parents[1]
N, SEG = 48, np.pi * 50 / 50


def quiet(**kw) -> PlantParams:
    base = dict(bead_noise_log_sigma=0.0, measurement=MeasurementNoise(0, 0, 1, 0), samples_per_segment=2)
    base.update(kw)
    return PlantParams(**base)


def test_linear_hotness_has_no_cap_and_saturating_tends_to_the_hot_model():
    lin = quiet(hot_energy_j=1e5)
    assert lin.hotness_max is None
    # 3.5 x the hot energy: w = 3.5 (the old hand cap of 3 is gone)
    assert float(hotness_of(lin, 3.5e5)) == pytest.approx(3.5, rel=1e-12)
    sat = quiet(hot_energy_j=1e5, hotness_law="saturating")
    assert float(hotness_of(sat, 1e5)) == pytest.approx(1 - np.exp(-1.0), rel=1e-12)
    # a very hot part deposits the hot model exactly under the saturating law
    v = np.linspace(3, 17, N)
    plant = Plant(dataclasses.replace(sat, initial_energy_j=1e9, tau_s=1e6), N, SEG)
    np.testing.assert_allclose(plant.deposit_layer(v, 1, noise=False).dh_mm, np.exp(-0.37 * np.log(v) + 1.215),
                               rtol=1e-9)


@pytest.mark.parametrize("law", ["linear", "saturating"])
def test_steady_hotness_is_the_limit_of_repeated_layers(law):
    """Heat in and out balance: 400 layers of 23.5 s arc + 10 s dwell end at the closed-form steady state."""
    p = quiet(tau_s=300.0, hot_energy_j=2e5, arc_power_w=1000.0, hotness_law=law)
    plant = Plant(p, N, SEG)
    v = np.full(N, 6.0)
    arc_s = N * SEG / 6.0
    for _ in range(400):
        plant.cool(10.0)
        plant.deposit_layer(v, 1, noise=False)
    assert plant.hotness == pytest.approx(steady_hotness(p, arc_s, 10.0), rel=1e-9)
    # bounded by the heat balance: never above P tau / E_hot (1.5 here), with no cap
    assert plant.hotness < 1.5


def test_interval_and_coverage_exact():
    s = np.arange(101, dtype=float)[:, None] * np.ones((1, 3))
    lo, med, hi = val.interval(s, 0.9)
    np.testing.assert_allclose(lo, 5.0)
    np.testing.assert_allclose(med, 50.0)
    np.testing.assert_allclose(hi, 95.0)
    real = np.array([4.0, 5.0, 95.0, 96.0, np.nan])
    assert val.coverage(real, np.full(5, 5.0), np.full(5, 95.0)) == pytest.approx(0.5)


def test_cluster_robust_covariance_matches_the_spread_of_refits(monkeypatch):
    """The sandwich standard error against the empirical spread of the estimate over 300 data sets; the
    plain s^2 (J'J)^-1 underestimates it (the residuals of a cluster are correlated)."""
    n = cal.X0.size
    monkeypatch.setattr(cal, "LO", np.full(n, -1e9))
    monkeypatch.setattr(cal, "HI", np.full(n, 1e9))
    rng = np.random.default_rng(7)
    x_true = np.linspace(-1, 1, n)
    # one design, many noise draws; the regressors vary mostly between clusters (as a layer's residuals
    # share the layer's parameters' effect), so correlated errors within a cluster do not average out
    J_fixed = np.repeat(rng.standard_normal((60, n)), 8, axis=0) + 0.2 * rng.standard_normal((60 * 8, n))
    ests, robust, plain = [], [], []
    for _ in range(300):
        e = np.repeat(rng.standard_normal(60), 8) * 0.5 + 0.1 * rng.standard_normal(480)
        y = J_fixed @ x_true + e
        x_hat = np.linalg.lstsq(J_fixed, y, rcond=None)[0]
        fit = cal.FitResult(None, {}, x_hat, J_fixed, y - J_fixed @ x_hat, 8, ())
        ests.append(x_hat)
        robust.append(np.sqrt(np.diag(val.parameter_covariance(fit))))
        plain.append(np.sqrt(np.diag(val.parameter_covariance(fit, robust=False))))
    sd = np.std(np.array(ests), axis=0)
    ratio_robust = np.median(np.array(robust), axis=0) / sd
    ratio_plain = np.median(np.array(plain), axis=0) / sd
    assert np.all(np.abs(ratio_robust - 1) < 0.3), ratio_robust
    assert np.median(ratio_plain) < 0.6, ratio_plain


def test_parameters_at_a_bound_or_held_are_not_drawn():
    n = cal.X0.size
    x = cal.X0.copy()
    x[cal.FIT_NAMES.index("standoff_loss_per_mm")] = cal.LO[cal.FIT_NAMES.index("standoff_loss_per_mm")]
    rng = np.random.default_rng(1)
    J = rng.standard_normal((48 * 10, n))
    fit = cal.FitResult(None, {}, x, J, 0.3 * rng.standard_normal(480), 48, (0,))
    cov = val.parameter_covariance(fit)
    i = cal.FIT_NAMES.index("standoff_loss_per_mm")
    assert cov[i, i] == 0 and cov[0, 0] == 0 and cov[1, 1] > 0
    xs = val.draw_parameters(fit, cov, 20, rng)
    np.testing.assert_array_equal(xs[0], x)
    assert np.all(xs[:, i] == x[i]) and np.all(xs[:, 0] == x[0])
    assert np.all(xs >= cal.LO) and np.all(xs <= cal.HI) and np.ptp(xs[:, 1]) > 0


def test_window_drifts_recover_a_known_increment_bias():
    """A 'real' run that is the plant's own free replay plus 0.02 mm more per layer: every window of the
    windowed replay drifts by exactly 0.02 mm/layer on every segment."""
    run = cal.read_run(FIX / "closed_loop_cold_model.csv")
    run = cal.RealRun(run.name, run.speed[:40], run.error[:40], run.direction[:40])
    p = dataclasses.replace(PlantParams(tau_s=800.0, hot_energy_j=4e5, reflow=0.1, start_deficit=0.5),
                            samples_per_segment=4, measurement=MeasurementNoise(0, 0, 1, 0, 0.3, 0.8, 0.0))
    dh = np.full(N, 1.7)
    free = cal.replay(p, run, dh)
    fake = cal.RealRun(run.name, run.speed, free + 0.02 * np.arange(40)[:, None], run.direction)
    pool = val.window_drifts(p, [fake], dh, window=15)
    assert pool.shape == (3, N)
    np.testing.assert_allclose(pool, 0.02, atol=1e-9)
    paths = val.model_error_paths(pool, 40, 15, 3, np.random.default_rng(0))
    np.testing.assert_array_equal(paths[0], 0.0)
    np.testing.assert_allclose(paths[1, :, 0], 0.02 * np.arange(40), atol=1e-9)
    # the plant's own noisy replay as the 'real' run: its drift is noise the bootstrap draws already,
    # so the de-noised pool is mostly gone (the noise share is itself estimated from 4 noisy replays)
    noisy = dataclasses.replace(p, bead_noise_log_sigma=0.08, measurement=MeasurementNoise(0.05, 0.15, 1, 0.08))
    full = cal.read_run(FIX / "closed_loop_cold_model.csv")
    own = cal.RealRun(full.name, full.speed, cal.replay(noisy, full, dh, noise=True, seed=5), full.direction)
    raw = val.window_drifts(noisy, [own], dh, window=15)
    shrunk = val.window_drifts(noisy, [own], dh, window=15, denoise=True)
    assert np.sqrt(np.mean(shrunk ** 2)) < 0.6 * np.sqrt(np.mean(raw ** 2))


def test_leave_one_out_on_the_real_fixtures_small():
    """A small leave-one-out (14 layers, 2 evaluations per fit, 3 draws, 1 simulated build): every run held out once, every
    figure with an interval around its median, the speed bins count every segment."""
    r = val.validate(FIX, laws=("linear",), max_nfev=2, draws=3, profiles=False, layers=14, sim_draws=1,
                     out=lambda *_: None)
    loo = r["models"]["linear"]["loo"]
    assert sorted(loo) == ["CC", "CH", "OH"]
    for k, f in loo.items():
        assert f["trained_on"] == [s for s in ("OH", "CC", "CH") if s != k]
        assert f["rmse_layers"] == [10]
        assert f["rmse_lo_mm"][0] <= f["rmse_pred_mm"][0] <= f["rmse_hi_mm"][0]
        assert f["mean_lo_mm"][0] <= f["mean_pred_mm"][0] <= f["mean_hi_mm"][0]
        assert f["sim_rmse_lo_mm"][0] <= f["sim_rmse_pred_mm"][0] <= f["sim_rmse_hi_mm"][0]
        assert 0.0 <= f["rmse_coverage"] <= 1.0 and 0.0 <= f["segment_coverage"] <= 1.0
        # the model-error pool: one drift row per window of the two training runs (14 layers: one each)
        assert f["model_error_windows"] == 2 and f["model_error_rate_mm_per_layer"] > 0
        assert sum(c["n"] for c in f["one_step_by_speed"]) == int(np.isfinite(
            cal.read_run(FIX / f"{next(n for n, s in cal.SHORT.items() if s == k)}.csv").error[1:14]).sum())
    # the open-loop build stays in 4-12 mm/s; only the closed-loop ones reach 3-4 and 12-17 mm/s
    seg = r["segments_per_speed_bin"]
    assert seg["OH"][0] == 0 and seg["OH"][-1] == 0 and seg["CC"][0] > 0 and seg["CH"][-1] > 0
    assert "| OH (CC+CH) | RMS error |" in val.markdown(r)


def test_validate_cli_bad_data_folder_is_one_line_exit_2(tmp_path):
    env = {"PYTHONPATH": str(REPO / "python" / "supervisor"), "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-m", "arcloop", "twin", "validate", "--data", str(tmp_path / "none"),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2
    assert r.stderr.splitlines() == [f"arcloop twin validate: error: {tmp_path / 'none'}: no such folder "
                                     "(expected the rpi_bent_tube CSVs)"]
    assert not (tmp_path / "o").exists()
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in cal.RUNS:
        (bad / f"{name}.csv").write_text("layer,segment,dir,vel_set\n1,0,1,5\n")
    r = subprocess.run([sys.executable, "-m", "arcloop", "twin", "validate", "--data", str(bad),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1
    assert "open_loop_hot_model.csv: missing columns ['error']" in r.stderr
    assert not (tmp_path / "o").exists()
