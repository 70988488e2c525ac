"""The twin's true camera chain (arcloop.twin.camera_truth): drawn per build from the calibration spreads,
seeded, recorded (atomic JSON, round trip), the overrides and the ideal camera; the options' validation;
the renderer's reflection and saturation; the measurement statistics estimator on errors of known make-up."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from arcloop.config import schema
from arcloop.config.cell import CameraConfig, CellConfig, load_cell_config
from arcloop.loop.cells import TwinOptions
from arcloop.twin.camera_truth import (TRUTH_FILE, CameraSpreads, CameraTruth, draw_camera_truth,
                                       rotation_from_axis_angle, truth_for_build)
from arcloop.twin.measurement_stats import measurement_statistics
from arcloop.twin.renderer import Renderer, RendererConfig, Scene, pinhole_projector
from arcloop.util.paths import CONFIG_DIR


@pytest.fixture(scope="module")
def camera() -> CameraConfig:
    return load_cell_config(CONFIG_DIR / "cell.yaml").camera


def test_the_draw_is_seeded_and_the_daemon_keeps_the_configured_camera(camera):
    a, b, c = draw_camera_truth(camera, 7), draw_camera_truth(camera, 7), draw_camera_truth(camera, 8)
    assert a.to_dict() == b.to_dict()
    assert a.true.fx != c.true.fx and a.true.time_offset_s != c.true.time_offset_s
    # the configured chain is the cell YAML's, untouched
    assert (a.configured.fx, a.configured.cy, a.configured.distortion) == (camera.fx, camera.cy,
                                                                            list(camera.distortion))
    np.testing.assert_array_equal(a.configured.X_FC_array, np.asarray(camera.hand_eye_matrix()))
    # the true hand-eye is the configured one composed with the recorded error (camera frame)
    dX = np.eye(4)
    dX[:3, :3] = rotation_from_axis_angle(np.asarray(a.hand_eye_rotation_error_rad))
    dX[:3, 3] = a.hand_eye_translation_error_mm
    np.testing.assert_allclose(a.true.X_FC_array, a.configured.X_FC_array @ dX, atol=1e-12)
    R = a.true.X_FC_array[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_the_drawn_errors_have_the_spreads(camera):
    sp = CameraSpreads()
    ts = [draw_camera_truth(camera, s) for s in range(400)]
    fx = np.array([t.true.fx / camera.fx - 1 for t in ts])
    cy = np.array([t.true.cy - camera.cy for t in ts])
    rot = np.array([t.hand_eye_rotation_error_rad for t in ts])
    off = np.array([t.true.time_offset_s for t in ts])
    # 400 draws: a std within ~+-15 % of its spread (4 sigma of the sample std is ~14 %)
    assert fx.std() == pytest.approx(sp.focal_rel, rel=0.15) and abs(fx.mean()) < 4 * sp.focal_rel / 20
    assert cy.std() == pytest.approx(sp.principal_px, rel=0.15)
    assert rot.std(axis=0) == pytest.approx([math.radians(sp.hand_eye_rotation_deg)] * 3, rel=0.15)
    assert off.std() == pytest.approx(sp.time_offset_s, rel=0.15) and abs(off.mean() - sp.time_offset_mean_s) < 0.001
    drops = np.array([t.scene.frame_drop for t in ts])
    assert drops.min() >= sp.frame_drop[0] and drops.max() <= sp.frame_drop[1]
    refl = np.array([t.scene.reflection for t in ts])
    assert refl.min() >= sp.reflection[0] and refl.max() <= sp.reflection[1]


def test_none_is_the_ideal_camera_and_the_overrides_win(camera):
    t = draw_camera_truth(camera, 3, "none")
    assert t.true == t.configured
    assert all(v == 0 for k, v in vars(t.scene).items() if k != "arc_wander_corr_s")
    t = draw_camera_truth(camera, 3, "none", frame_drop_fraction=0.25, camera_time_offset_s=-0.04)
    assert (t.scene.frame_drop, t.true.time_offset_s) == (0.25, -0.04)
    assert t.overrides == {"frame_drop_fraction": 0.25, "camera_time_offset_s": -0.04}
    d = draw_camera_truth(camera, 3, frame_drop_fraction=0.1)
    # an override changes only itself: the rest of the draw stays as without it
    plain = draw_camera_truth(camera, 3)
    assert d.true == plain.true and d.scene.reflection == plain.scene.reflection and d.scene.frame_drop == 0.1
    with pytest.raises(ValueError, match="camera_errors"):
        draw_camera_truth(camera, 3, "some")


def test_the_record_round_trips_and_a_resumed_build_keeps_its_camera(camera, tmp_path):
    t = truth_for_build(tmp_path, camera, 11)
    path = tmp_path / TRUTH_FILE
    on_disk = json.loads(path.read_text())
    assert on_disk["seed"] == 11 and on_disk["true"]["fx"] == t.true.fx
    assert on_disk["hand_eye_rotation_error_deg"] == pytest.approx(np.degrees(t.hand_eye_rotation_error_rad))
    assert sorted(p.name for p in tmp_path.iterdir()) == [TRUTH_FILE]    # no temp file left
    back = CameraTruth.read(path)
    assert back.to_dict() == t.to_dict()
    # the build folder's camera is read back, whatever the seed of the resumed build
    assert truth_for_build(tmp_path, camera, 12).to_dict() == t.to_dict()
    path.write_text('{"seed": 1}')
    with pytest.raises(ValueError, match=f"{path}: not a twin camera truth record"):
        CameraTruth.read(path)


def test_the_true_camera_section_loads_as_a_cell_camera(camera):
    t = draw_camera_truth(camera, 5)
    cfg = schema.to_dict(load_cell_config(CONFIG_DIR / "cell.yaml"))
    cfg["camera"] = t.camera_section(cfg["camera"])
    cam = schema.from_mapping(CellConfig, cfg, "<test>").camera
    assert (cam.fx, cam.cy, list(cam.distortion)) == (t.true.fx, t.true.cy, t.true.distortion)
    np.testing.assert_allclose(np.asarray(cam.hand_eye_matrix()), t.true.X_FC_array, atol=1e-12)


@pytest.mark.parametrize("kw, needle", [
    ({"frame_drop_fraction": -0.1}, "--twin-frame-drop"), ({"frame_drop_fraction": 0.95}, "--twin-frame-drop"),
    ({"frame_drop_fraction": float("nan")}, "--twin-frame-drop"),
    ({"camera_time_offset_s": 2.0}, "--twin-camera-offset"),
    ({"camera_time_offset_s": float("inf")}, "--twin-camera-offset"),
    ({"camera_errors": "all"}, "--twin-camera-errors"),
    ({"daemon_camera": "best"}, "daemon_camera")])
def test_twin_options_name_the_bad_value(kw, needle):
    problems = TwinOptions(**kw).problems()
    assert len(problems) == 1 and problems[0].startswith(needle), problems
    assert TwinOptions(frame_drop_fraction=0.2, camera_time_offset_s=-0.05, camera_errors="none").problems() == []


def test_the_command_lines_refuse_a_bad_override(tmp_path):
    r = subprocess.run([sys.executable, "-m", "arcloop", "build", str(CONFIG_DIR / "parts" / "bent_tube_45.yaml"),
                        "--cell", "twin", "--out", str(tmp_path / "b"), "--twin-frame-drop", "1.5"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--twin-frame-drop: expected a fraction of frames 0..0.9, got 1.5" in r.stderr
    assert not (tmp_path / "b").exists()
    r = subprocess.run([sys.executable, "-m", "arcloop", "twin", "run", "--plan", str(tmp_path / "none.npz"),
                        "--camera-offset", "3"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "--camera-offset: expected a camera-to-controller offset of -1..1 s, got 3.0" in r.stderr


def _scene(mirror: bool) -> Scene:
    p = np.array([0.0, 0.0, 500.0])
    return Scene(t_ns=0, arc_on=True, p_C_arc=p, p_C_mirror=p + np.array([0.0, 6.0, 0.0]) if mirror else None)


def test_the_reflection_is_a_dimmer_blob_at_the_mirrored_point():
    cfg = dict(spatter_per_frame=0.0, peak_jitter=0.0, arc_invisible_probability=0.0, dropout_probability=0.0)
    proj = pinhole_projector()
    plain = Renderer(RendererConfig(**cfg), projector=proj, seed=1).render(_scene(False)).pixels.astype(float)
    refl = Renderer(RendererConfig(reflection_fraction=0.3, **cfg), projector=proj, seed=1).render(_scene(True))
    px = refl.pixels.astype(float)
    u, v = proj(np.array([[0.0, 6.0, 500.0]]))[0]
    gain = px[int(round(v)), int(round(u))] - plain[int(round(v)), int(round(u))]
    # 0.3 x the core's peak x a flicker in 0.5..1.5, a little less at the pixel centre nearest the blob's
    assert 0.3 * 22000 * 0.5 * 0.8 < gain < 0.3 * 22000 * 1.5
    uv0 = proj(np.array([[0.0, 0.0, 500.0]]))[0]
    assert px[int(round(uv0[1])), int(round(uv0[0]))] > px[int(round(v)), int(round(u))]   # dimmer than the arc


def test_a_saturated_frame_clips_the_core_to_a_plateau():
    cfg = RendererConfig(spatter_per_frame=0.0, arc_invisible_probability=0.0, saturation_probability=1.0)
    px = Renderer(cfg, seed=2).render(_scene(False)).pixels
    assert int(px.max()) == 65535 and int((px == 65535).sum()) >= 20   # a plateau, not a peak pixel


def test_the_statistics_estimator_recovers_errors_of_known_make_up():
    rng = np.random.default_rng(0)
    L, n = 60, 50
    ds = np.full(n, 3.0)
    s = np.arange(n) * 3.0
    h = 10 + np.array([np.sin(2 * np.pi * s / 150.0 + i) for i in range(L)])       # the true surface
    d = np.array([1 if i % 2 == 0 else -1 for i in range(L)])
    lag, start, stop = 0.4, 0.6, 1.7
    slope = np.gradient(h, 3.0, axis=1)
    e = -lag * d[:, None] * slope + 0.05 * rng.standard_normal((L, 1)) + 0.08 * rng.standard_normal((L, n))
    first = np.where(d == 1, 0, n - 1)
    last = np.where(d == 1, n - 1, 0)
    e[np.arange(L), first] += start
    e[np.arange(L), last] += stop
    st = measurement_statistics(h + e, h, d, ds)
    assert st.lag_mm == pytest.approx(lag, abs=0.03)
    assert st.start_bias_mm == pytest.approx(start, abs=0.05) and st.stop_bias_mm == pytest.approx(stop, abs=0.05)
    assert st.layer_sigma_mm == pytest.approx(0.05, abs=0.015) and st.white_sigma_mm == pytest.approx(0.08, abs=0.01)
    assert st.smooth_sigma_mm < 0.03


def test_the_twin_cell_draws_through_the_true_camera_and_stamps_with_its_clock(camera):
    """TwinCell with a recorded truth: its camera model and hand-eye are the TRUE ones, its renderer has the
    scene effects, and each frame's stamp is the controller's instant plus the offset, with the jitter."""
    import dataclasses

    from arcloop.config.process import load_process
    from arcloop.plan import planner
    from arcloop.twin.cell import TwinCell, TwinSettings
    from arcloop.twin.plant import default_plant_params
    from arcloop.util.paths import REPO

    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    truth = draw_camera_truth(camera, 9, camera_time_offset_s=0.004)
    cfg = load_cell_config(CONFIG_DIR / "cell.yaml")
    cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, ftp_password="x"))
    cell = TwinCell(cfg, plan, default_plant_params(), None, None,
                    TwinSettings(seed=9, render_idle=True, camera_truth=truth))
    try:
        # the cell's projection is the true camera's (OpenCV's model written out here), not the configured one's
        p = np.array([10.0, 5.0, 500.0])
        np.testing.assert_allclose(cell.camera.project(p), _opencv_project(truth.true, p), atol=1e-9)
        assert np.abs(np.asarray(cell.camera.project(p)) - _opencv_project(truth.configured, p)).max() > 0.1
        np.testing.assert_array_equal(cell.X_FC, truth.true.X_FC_array)
        rc = cell.renderer.config
        assert (rc.reflection_fraction, rc.dropout_probability, rc.peak_jitter) == (
            truth.scene.reflection, truth.scene.frame_drop, truth.scene.flicker)
        t0 = cell.emu.snapshot().time_s
        stamps = np.array([cell._scene().t_ns for _ in range(300)]) * 1e-9 - t0
        assert np.mean(stamps) == pytest.approx(0.004, abs=3 * truth.scene.stamp_jitter_s / np.sqrt(300))
        assert np.std(stamps) == pytest.approx(truth.scene.stamp_jitter_s, rel=0.2)
        assert cell.status()["camera_truth"] == truth.to_dict()
    finally:
        cell.emu.stop()


def _opencv_project(c, p: np.ndarray) -> np.ndarray:
    k1, k2, p1, p2, k3 = c.distortion
    x, y = p[0] / p[2], p[1] / p[2]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.array([c.fx * xd + c.cx, c.fy * yd + c.cy])
