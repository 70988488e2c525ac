"""The twin's deposition plant: its limits, thermal drift, part effects, persistence, and the
calibration against the real bent-tube builds (fixtures copied from ../shared/data, see README)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from arcloop.twin import calibrate as cal
from arcloop.twin.plant import COLD, HOT, MeasurementNoise, Plant, PlantParams, default_plant_params, load_plant_params
from conftest import FIXTURES

FIX = FIXTURES / "rpi_bent_tube"
N = 48
SEG = np.pi


def quiet(**kw) -> PlantParams:
    """A noise-free plant with no part effects."""
    base = dict(bead_noise_log_sigma=0.0, measurement=MeasurementNoise(0, 0, 1, 0), samples_per_segment=4)
    base.update(kw)
    return PlantParams(**base)


def test_cold_and_hot_models_are_the_limits():
    v = np.linspace(3, 17, N)
    cold = Plant(quiet(arc_power_w=0.0, initial_energy_j=0.0), N, SEG)
    res = cold.deposit_layer(v, 1, noise=False)
    np.testing.assert_allclose(res.dh_mm, np.exp(-0.4619 * np.log(v) + 1.647), rtol=1e-9)
    # a saturated part (energy >> hot_energy, saturating hotness law) deposits the hot model
    hot = Plant(quiet(hot_energy_j=1.0, initial_energy_j=1e6, tau_s=1e6, hotness_law="saturating"), N, SEG)
    res = hot.deposit_layer(v, 1, noise=False)
    np.testing.assert_allclose(res.dh_mm, np.exp(-0.37 * np.log(v) + 1.215), rtol=1e-9)
    # in between, the bead lies between the two limits
    mid = Plant(quiet(hot_energy_j=3e4, tau_s=600.0), N, SEG)
    dh = mid.deposit_layer(v, 1, noise=False).dh_mm
    assert np.all(dh < COLD.dh(v)) and np.all(dh > HOT.dh(v))


def test_part_heats_with_arc_energy_and_cools_in_pauses():
    v = np.full(N, 6.0)
    p = quiet(tau_s=300.0, hot_energy_j=5e4, arc_power_w=1000.0)
    a = Plant(p, N, SEG)
    dh1 = a.deposit_layer(v, 1, noise=False).dh_mm.mean()
    dh2 = a.deposit_layer(v, -1, noise=False).dh_mm.mean()
    assert dh2 < dh1                       # hotter part: lower bead
    # energy after one layer: theta = P tau (1 - exp(-t/tau)) with t = path length / v
    b = Plant(p, N, SEG)
    b.deposit_layer(v, 1, noise=False)
    t = N * SEG / 6.0
    assert b.theta_j == pytest.approx(1000.0 * 300.0 * (1 - np.exp(-t / 300.0)), rel=1e-9)
    theta = b.theta_j
    b.cool(120.0)
    assert b.theta_j == pytest.approx(theta * np.exp(-120.0 / 300.0), rel=1e-12)
    # a long pause between layers gives a taller next bead than no pause
    c = Plant(p, N, SEG)
    c.deposit_layer(v, 1, noise=False)
    c.cool(3000.0)
    assert c.deposit_layer(v, -1, noise=False).dh_mm.mean() > dh2


def test_arc_start_stop_and_direction():
    v = np.full(N, 6.0)
    p = quiet(arc_power_w=0.0, start_deficit=0.5, start_length_mm=3.0, stop_excess=0.4, stop_length_mm=3.0)
    fwd = Plant(p, N, SEG).deposit_layer(v, 1, noise=False).dh_mm
    rev = Plant(p, N, SEG).deposit_layer(v, -1, noise=False).dh_mm
    mid = COLD.dh(6.0)
    assert fwd[0] < 0.8 * mid and fwd[-1] > 1.1 * mid and fwd[N // 2] == pytest.approx(mid, rel=1e-6)
    np.testing.assert_allclose(rev, fwd[::-1], rtol=1e-9)   # reverse travel mirrors the ends
    g = 0.05
    pf = Plant(quiet(arc_power_w=0.0, direction_log_gain=g), N, SEG).deposit_layer(v, 1, noise=False).dh_mm
    pr = Plant(quiet(arc_power_w=0.0, direction_log_gain=g), N, SEG).deposit_layer(v, -1, noise=False).dh_mm
    np.testing.assert_allclose(pf / pr, np.exp(2 * g), rtol=1e-9)


def test_standoff_grows_when_layers_fall_short_and_flags():
    p = quiet(arc_power_w=0.0, standoff_nominal_mm=15.0, standoff_limit_mm=20.0, standoff_loss_per_mm=0.01)
    plant = Plant(p, N, SEG)
    dh_plan = COLD.dh(6.0) * 1.3          # the plan asks for 30 % more than the part deposits
    flagged_at = None
    for i in range(1, 40):
        res = plant.deposit_layer(np.full(N, 6.0), 1 if i % 2 else -1, planned_surface_mm=np.full(N, (i - 1) * dh_plan))
        expect_ctwd = 15.0 + (i - 1) * dh_plan - (res.height_mm - res.dh_mm)
        np.testing.assert_allclose(res.ctwd_mm, expect_ctwd, atol=1e-9)
        if res.flagged and flagged_at is None:
            flagged_at = i
    assert flagged_at is not None and plant.flags[flagged_at - 1] and not plant.flags[flagged_at - 2]
    # and the deposition falls off with the stand-off
    assert res.dh_mm.mean() < COLD.dh(6.0) * (1 - 0.01 * 5)


def test_save_load_continues_the_same_part(tmp_path):
    p = default_plant_params()
    v = np.linspace(4, 9, N)
    whole = Plant(p, N, SEG, seed=7)
    for i in range(6):
        whole.deposit_layer(v, 1 if i % 2 == 0 else -1)
        whole.cool(10.0)
    first = Plant(p, N, SEG, seed=7)
    for i in range(3):
        first.deposit_layer(v, 1 if i % 2 == 0 else -1)
        first.cool(10.0)
    f = tmp_path / "part.npz"
    first.save(f)
    assert not list(tmp_path.glob(".*tmp"))       # no temp file left behind
    # the bytes the build stores per layer (TwinCell.state_bytes) hold the same part as the file
    import io
    again = Plant.load(io.BytesIO(first.to_bytes()))
    np.testing.assert_array_equal(again.surface_mm, first.surface_mm)
    assert again.layers == 3 and again.rng.bit_generator.state == first.rng.bit_generator.state
    resumed = Plant.load(f)
    assert resumed.layers == 3
    for i in range(3, 6):
        resumed.deposit_layer(v, 1 if i % 2 == 0 else -1)
        resumed.cool(10.0)
    np.testing.assert_array_equal(resumed.surface_mm, whole.surface_mm)
    assert resumed.theta_j == whole.theta_j and resumed.time_s == pytest.approx(whole.time_s)
    np.testing.assert_array_equal(np.array(resumed.history), np.array(whole.history))


def test_bad_input_is_rejected():
    plant = Plant(quiet(), N, SEG)
    with pytest.raises(ValueError, match="speeds_mm_s"):
        plant.deposit_layer(np.zeros(N), 1)
    with pytest.raises(ValueError, match="direction"):
        plant.deposit_layer(np.ones(N), 0)


def test_committed_config_is_valid_and_fitted():
    p = load_plant_params(Path(cal.__file__).resolve().parents[4] / "config" / "twin" / "plant.yaml")
    assert p.fit and p.fit["fit"]["runs"] == ["OH", "CC", "CH"]
    assert (p.cold_a, p.cold_b, p.hot_a, p.hot_b) == (-0.4619, 1.647, -0.37, 1.215)


def test_measurement_noise_estimator_recovers_synthetic_noise():
    """Synthetic builds: smooth true errors + known white measurement noise -> the estimator."""
    rng = np.random.default_rng(3)
    sigma = 0.3
    runs = []
    for name in cal.RUNS:
        layers = np.arange(105)[:, None]
        true = 0.01 * layers * np.cos(np.linspace(0, 2 * np.pi, N))[None, :]
        e = true + sigma * rng.standard_normal((105, N))
        runs.append(cal.RealRun(name, np.full((105, N), 6.0), e, np.where(np.arange(105) % 2 == 0, 1, -1)))
    noise, _, _ = cal.estimate_measurement_noise(runs)
    total = np.sqrt(noise.layer_sigma_mm ** 2 + noise.smooth_sigma_mm ** 2 + noise.white_sigma_mm ** 2)
    assert total == pytest.approx(sigma, rel=0.1)
    assert noise.smooth_sigma_mm < 0.1              # white noise has no correlated part


def test_real_data_reading_flips_reverse_layers():
    oh = cal.read_run(FIX / "open_loop_hot_model.csv")
    assert oh.speed.shape == (105, 48)
    # the open-loop plan is the same in path order on every layer
    assert np.ptp(oh.speed, axis=0).max() < 1e-9
    assert set(np.unique(oh.direction)) == {-1, 1}


def test_cold_calibration_fit_is_robust_to_the_failed_bead():
    c = cal.fit_cold_calibration(FIX / "cold_calibration.csv")
    assert c["outliers"] >= 1
    assert c["a"] == pytest.approx(-0.4619, abs=0.05) and c["b"] == pytest.approx(1.647, abs=0.1)


def test_calibrated_plant_replays_the_real_open_loop_build():
    """The real open-loop run's speeds through the committed plant: the error grows as it did."""
    runs = cal.read_runs(FIX)
    dh_nom = cal.nominal_increment(runs)
    p = dataclasses.replace(default_plant_params(), samples_per_segment=4)
    oh = runs[0]
    e = cal.replay(p, oh, dh_nom)
    sim, real = cal.per_layer_rmse(e), cal.per_layer_rmse(oh.error)
    assert real[-1] == pytest.approx(10.55, abs=0.01)      # the fixture is the real run
    assert sim[-1] == pytest.approx(real[-1], rel=0.2)
    # mean error goes negative (layers fall short), like the real build
    assert np.nanmean(e[-1]) < -5 and np.nanmean(oh.error[-1]) < -5
    # windowed replay of all three builds: within the measurement noise floor
    for r in runs:
        ew = cal.replay(p, r, dh_nom, window=15)
        assert np.sqrt(np.nanmean((ew - r.error)[1:] ** 2)) < 1.0


def test_twin_cell_deposits_a_layer_at_the_speeds_of_its_uploaded_job():
    """The twin cell's controller runs a reverse layer: the plant gets the job's own V= speeds, back in
    path order; a job whose welding moves do not match the part's segments deposits nothing."""
    from _dx200_layer import circular_layer
    from arcloop.config.cell import load_cell_config
    from arcloop.config.process import load_process
    from arcloop.dx200.client import Dx200Client
    from arcloop.inform import WriterConfig, format_speed, layer_job_from_plan, write_layer_job
    from arcloop.plan import planner
    from arcloop.twin.cell import TwinCell, TwinSettings
    from arcloop.util.paths import REPO

    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    layer = 5
    assert plan.directions[layer] == -1 and not plan.is_base[layer]
    plan.v_nom[layer] = np.linspace(4.0, 12.0, plan.n_segments)      # not symmetric: the order shows
    params = quiet(arc_power_w=0.0, initial_energy_j=0.0)
    cell = TwinCell(load_cell_config(REPO / "config/cell.yaml"), plan, params, None, None,
                    TwinSettings(time_scale=400.0))
    writer = WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0)
    wrong, _ = circular_layer(name=f"BENT_TUBE_45_L{layer + 1:03d}")     # 48 welding moves, the part has 50
    jobs = [write_layer_job(wrong, writer), write_layer_job(layer_job_from_plan(plan, layer), writer)]
    cell.emu.start()
    try:
        c = Dx200Client("127.0.0.1", cell.emu.ports["command_port"], cell.emu.ports["ftp_port"], timeout_s=3.0)
        with c:
            c.svon(True)
            layers = []
            for written in jobs:
                for f, text in written.files.items():
                    c.upload_job(f, text)
                c.start(written.main)
                c.wait_until(lambda st: not st.running, timeout_s=60, period_s=0.02)
                layers.append(cell.plant.layers)
    finally:
        cell.emu.stop()
    assert layers == [0, 1]
    pts = np.asarray(plan.path_xy, float)
    ref = Plant(params, plan.n_segments, np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1))
    v_path = np.array([float(format_speed(v)) for v in plan.v_nom[layer]])   # the job's V=, in path order
    ref.deposit_layer(v_path, -1, planned_surface_mm=np.asarray(plan.h_d[layer - 1], float))
    np.testing.assert_allclose(cell.plant.segment_heights(), ref.segment_heights(), rtol=1e-12)
    assert np.ptp(np.diff(ref.segment_heights())) > 0 and np.all(np.diff(ref.segment_heights()) < 0)


def test_the_cooling_hotness_the_camera_sees_is_the_models():
    """Plant.hotness_after (scalar math, every camera frame) against hotness_of of the cooled energy, for both
    hotness laws, with and without a cap; the state is left as it was."""
    from arcloop.twin.plant import hotness_of

    for law, cap in (("saturating", None), ("linear", None), ("linear", 1.3)):
        plant = Plant(quiet(hot_energy_j=2.0e5, initial_energy_j=3.5e5, tau_s=40.0, hotness_law=law,
                            hotness_max=cap), N, SEG)
        theta = plant.theta_j
        for s in (0.0, -1.0, 5.0, 60.0, 400.0):
            want = float(hotness_of(plant.params, theta * np.exp(-max(0.0, s) / 40.0)))
            assert plant.hotness_after(s) == pytest.approx(want, rel=1e-12, abs=1e-15), (law, cap, s)
        assert plant.theta_j == theta
    assert Plant(quiet(hot_energy_j=1.0, initial_energy_j=10.0, hotness_law="linear", hotness_max=1.3),
                 N, SEG).hotness_after(0.0) == 1.3
