"""The angled-layer planner against closed-form values, its kinematics against FK, and its errors."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arcloop import core
from arcloop.plan import planner
from arcloop.config.process import load_process
from arcloop.config.schema import ConfigError, from_mapping

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
PART45 = REPO / "config" / "parts" / "bent_tube_45.yaml"
HOT = REPO / "config" / "process" / "er4043_160ipm_hot.yaml"
COLD = REPO / "config" / "process" / "er4043_160ipm_cold.yaml"


@pytest.fixture(scope="module")
def hot():
    return load_process(HOT)


@pytest.fixture(scope="module")
def plan45(hot):
    return planner.plan_part(planner.load_part(PART45), hot)


@pytest.fixture(scope="module")
def cell():
    return core.CellModel.from_urdf_file(str(REPO / "urdf" / "cell.urdf"))


def part_from(data: dict, tmp_path: Path | None = None) -> planner.PartConfig:
    data = dict(data)
    data.setdefault("source_dir", str(tmp_path or HERE))
    return from_mapping(planner.PartConfig, data, "<test part>")


SMALL = {"name": "small", "path": {"kind": "circle", "diameter_mm": 50.0, "segments": 24}, "angle_deg": 2.0,
         "dh_min_mm": 1.486, "dh_max_mm": 1.859,
         "placement": {"offset_mm": [150.0, -100.0, 0.0]}, "kinematics": {"turntable_deg": 180.0}}


def test_demo_part_closed_form_values(plan45, hot):
    # docs/process.md, demonstration part: theta = asin((1.859 - 1.486) / 50), POR = 1.859 / tan(theta) - 25.
    theta = math.asin((1.859 - 1.486) / 50.0)
    assert math.degrees(plan45.layer_angle_rad) == pytest.approx(0.42743, abs=5e-6)
    assert plan45.point_of_rotation_mm == pytest.approx(224.189, abs=5e-4)
    assert plan45.point_of_rotation_mm == pytest.approx(1.859 / math.tan(theta) - 25.0, rel=1e-12)
    assert plan45.n_angled_layers == math.ceil(math.radians(45.0) / theta) == 106
    assert plan45.n_layers == 107 and plan45.is_base[0] and not plan45.is_base[1:].any()
    assert plan45.n_segments == 50
    # Every point's increment is its distance to the axis times sin(theta): rebuild it here from the circle.
    ang = 2 * np.pi * np.arange(50) / 50
    pts = 25.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    mid = 0.5 * (pts + np.roll(pts, -1, axis=0))
    r = mid[:, 0] + plan45.point_of_rotation_mm  # axis at x = -POR
    dh = r * math.sin(theta)
    i = np.arange(1, 107)[:, None]
    np.testing.assert_allclose(plan45.h_d[1:], 4.0 + i * dh[None, :], rtol=1e-12)
    np.testing.assert_allclose(plan45.h_d[0], 4.0)
    np.testing.assert_allclose(np.diff(plan45.h_d, axis=0), plan45.dh_nom[1:], rtol=1e-10)
    np.testing.assert_allclose(plan45.v_nom[1:], np.exp((np.log(dh) - hot.b) / hot.a)[None, :].repeat(106, 0),
                               rtol=1e-12)
    np.testing.assert_allclose(plan45.v_nom[0], 5.0)
    # The envelope is pinned and reached by the hot model at about 5..9.15 mm/s.
    assert plan45.dh_nom[1:].max() <= 1.859 and plan45.dh_nom[1:].min() >= 1.486
    assert plan45.v_nom[1:].min() == pytest.approx(5.0, abs=0.01)
    assert plan45.v_nom[1:].max() == pytest.approx(9.15, abs=0.03)
    # Direction alternates every layer.
    np.testing.assert_array_equal(plan45.directions[:4], [1, -1, 1, -1])
    pts_order, seg_order = plan45.traversal(1)
    assert pts_order[0] == 50 and pts_order[-1] == 0 and seg_order[0] == 49
    moves = plan45.layer_moves(1, v=np.arange(50.0))
    np.testing.assert_array_equal(moves["v_mm_s"], np.arange(49.0, -1.0, -1.0))
    np.testing.assert_array_equal(moves["q_robot"][0], plan45.q_robot[1, 50])
    with pytest.raises(ValueError, match="expected 50 speeds"):
        plan45.layer_moves(2, v=np.ones(3))


def test_nominal_points_lie_on_the_rotated_layers(plan45):
    # Rotation preserves the distance to the axis; the angle above the base plane is i * theta.
    a = plan45.axis_point_P
    d = plan45.p_P - a
    r = np.hypot(d[..., 0], d[..., 2])
    np.testing.assert_allclose(r, r[:1].repeat(plan45.n_layers, 0), rtol=1e-12)
    phi = np.arctan2(d[..., 2], d[..., 0])
    np.testing.assert_allclose(phi, plan45.layer_angle[:, None].repeat(51, 1), atol=1e-12)
    # flatten_height inverts it: the chord midpoints of layer i map back to h_d[i].
    mid = 0.5 * (plan45.p_P[:, :-1] + plan45.p_P[:, 1:])
    np.testing.assert_allclose(plan45.flatten_height(mid)[1:], plan45.h_d[1:], atol=0.02)  # chord vs arc
    np.testing.assert_allclose(plan45.flatten_height(plan45.p_P[5, :-1]),
                               4.0 + 5 * (plan45.p_P[0, :-1, 0] - a[0]) * math.sin(plan45.layer_angle_rad), rtol=1e-12)


def test_ik_round_trip_over_the_whole_plan(plan45, cell):
    assert plan45.reachable.all(), plan45.problems(limit=5)
    L, n1 = plan45.q_robot.shape[:2]
    X_torch = core.forward_kinematics(cell, "ma2010", plan45.q_robot.reshape(-1, 6)).reshape(L, n1, 4, 4)
    X_target = plan45.X_WP[:, None] @ plan45.X_PT
    pos_err = np.linalg.norm(X_torch[..., :3, 3] - X_target[..., :3, 3], axis=-1)
    assert pos_err.max() < 1e-6  # mm
    rot_err = np.linalg.norm(X_torch[..., :3, :3] - X_target[..., :3, :3], axis=(-2, -1))
    assert rot_err.max() < 1e-8
    # Torch pointing along gravity everywhere.
    np.testing.assert_allclose(X_torch[..., :3, 2], np.broadcast_to([0, 0, -1.0], X_torch[..., :3, 2].shape),
                               atol=1e-9)
    lim = cell.limits("ma2010")
    assert np.all(plan45.q_robot >= lim["lower"]) and np.all(plan45.q_robot <= lim["upper"])
    assert plan45.joint_speed_ok.all()
    # The positioner pose of each layer is FK of its joints (placement offset on top).
    X_WS = core.forward_kinematics(cell, "d500b", plan45.q_pos[:, 0])
    np.testing.assert_allclose(X_WS[:, :3, :3], plan45.X_WP[:, :3, :3], atol=1e-12)
    # The torch TCP position in world is the nominal point carried by the positioner.
    p_W = (plan45.X_WP[:, None, :3, :3] @ plan45.p_P[..., None])[..., 0] + plan45.X_WP[:, None, :3, 3]
    np.testing.assert_allclose(X_torch[..., :3, 3], p_W, atol=1e-6)


def test_positioner_keeps_the_deposition_direction_along_gravity(plan45, cell):
    # The layer normal from the layer's own points (plane fit), independent of the planner's normals.
    for i in range(plan45.n_layers):
        pts = plan45.p_P[i, :-1]
        _, _, vt = np.linalg.svd(pts - pts.mean(axis=0))
        n = vt[2] * np.sign(vt[2, 2])
        R_WS = core.forward_kinematics(cell, "d500b", plan45.q_pos[i, 0])[:3, :3]
        up = R_WS @ n  # the demo part has placement yaw 0: R_SP = identity
        angle = math.degrees(math.atan2(np.linalg.norm(np.cross(up, [0, 0, 1])), up[2]))
        assert angle < 0.1, f"layer {i}: {angle} deg"
    assert np.nanmax(plan45.gravity_error_deg) < 1e-9
    lim = cell.limits("d500b")
    assert np.all(np.abs(plan45.q_pos[:, :, 0]) <= lim["upper"][0])
    # Within a layer the positioner holds still; the tilt grows with the layer angle.
    assert np.ptp(plan45.q_pos, axis=1).max() == 0.0
    np.testing.assert_allclose(np.abs(plan45.q_pos[:, 0, 0]), plan45.layer_angle, atol=1e-12)


def test_camera_watches_every_layer_from_500_mm_15_deg_down(plan45, cell):
    assert (plan45.camera_status == 0).all()
    X_WC = core.forward_kinematics(cell, "ma1440", plan45.q_camera)
    np.testing.assert_allclose(X_WC, plan45.X_WC, atol=1e-6)
    for i in (0, 40, plan45.n_layers - 1):
        for k in (0, 25):
            p_W = core.forward_kinematics(cell, "ma2010", plan45.q_robot[i, k])[:3, 3]
            p_C = np.linalg.solve(X_WC[i], np.append(p_W, 1.0))[:3]
            assert 470 < np.linalg.norm(p_C) < 530  # about 500 mm from the torch
            assert math.degrees(math.atan2(np.hypot(p_C[0], p_C[1]), p_C[2])) < 3.5  # near the optical axis
        z_C = X_WC[i, :3, 2]
        assert math.degrees(math.asin(-z_C[2])) == pytest.approx(15.0, abs=1e-6)  # looking 15 deg down


def test_plan_save_load_and_pulses(plan45, tmp_path, cell):
    path = plan45.save(tmp_path / "plan.npz")
    back = planner.Plan.load(path)
    for name in planner.Plan._ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(plan45, name))
    assert back.summary() == plan45.summary()
    pulses = core.joints_to_pulses(cell, "ma2010", back.q_robot[3])
    assert pulses.shape == (51, 6)
    with pytest.raises(ConfigError, match="not an arcloop plan"):
        (tmp_path / "bad.npz").write_bytes(b"nope")
        planner.Plan.load(tmp_path / "bad.npz")


def test_envelope_derived_from_the_model_when_not_pinned(hot):
    data = dict(SMALL)
    data.pop("dh_min_mm")
    data.pop("dh_max_mm")
    plan = planner.plan_part(part_from(data), hot, kinematics=False)
    lo, hi = hot.height_bounds()
    assert plan.dh_min_mm == pytest.approx(hot.model().height(17.0)) == pytest.approx(lo)
    assert plan.dh_max_mm == pytest.approx(hot.model().height(3.0)) == pytest.approx(hi)
    assert plan.layer_angle_rad == pytest.approx(math.asin((hi - lo) / 50.0), rel=1e-12)
    assert plan.v_nom[1:].min() >= 3.0 - 1e-9 and plan.v_nom[1:].max() <= 17.0 + 1e-9
    assert "speed bounds" in plan.summary()["envelope"]


def test_polyline_path_from_csv(tmp_path, hot):
    (tmp_path / "square.csv").write_text("x_mm,y_mm\n-20,-20\n20,-20\n20,20\n-20,20\n")
    data = dict(SMALL, path={"kind": "polyline", "csv": "square.csv", "segments": 40})
    plan = planner.plan_part(part_from(data, tmp_path), hot, kinematics=False)
    assert plan.n_segments == 40 and plan.extent_mm == pytest.approx(40.0)
    theta = math.asin((1.859 - 1.486) / 40.0)
    assert plan.layer_angle_rad == pytest.approx(theta)
    assert plan.point_of_rotation_mm == pytest.approx(1.859 / math.tan(theta) - 20.0)
    plan4 = planner.plan_part(part_from(dict(data, path={"kind": "polyline", "csv": "square.csv"}), tmp_path), hot,
                              kinematics=False)
    assert plan4.n_segments == 4


def test_bend_radius_pinned(hot):
    plan = planner.plan_part(part_from(dict(SMALL, bend_radius_mm=300.0)), hot, kinematics=False)
    assert plan.point_of_rotation_mm == 300.0
    assert plan.layer_angle_rad == pytest.approx(math.atan(1.859 / 325.0))
    assert plan.dh_nom[1:].min() >= 1.486


@pytest.mark.parametrize("change, match", [
    ({"bend_radius_mm": 60.0}, "bend_radius_mm: the envelope ratio dh_max/dh_min"),
    ({"bend_radius_mm": 20.0}, "bend_radius_mm: 20 mm must exceed half"),
    ({"path": {"kind": "circle", "diameter_mm": 0.0, "segments": 10}}, "diameter_mm"),
    ({"path": {"kind": "circle", "diameter_mm": -5.0, "segments": 10}}, "diameter_mm"),
    ({"angle_deg": -10.0}, "angle_deg"),
    ({"angle_deg": 0.0}, "angle_deg"),
    ({"dh_min_mm": 1.0}, "dh_min_mm: 1 mm needs .* above v_max_mm_s"),
    ({"dh_max_mm": 2.5}, "dh_max_mm: 2.5 mm needs .* below v_min_mm_s"),
    ({"dh_min_mm": 1.9}, "dh_max_mm: 1.859 mm must be above dh_min_mm"),
    ({"path": {"kind": "circle", "diameter_mm": 0.2, "segments": 10}}, "extent"),
    ({"path": {"kind": "polyline"}}, "csv: required"),
    ({"bogus": 1}, "bogus: unknown key"),
])
def test_infeasible_parts_name_the_quantity(hot, change, match):
    with pytest.raises(ConfigError, match=match):
        planner.plan_part(part_from(dict(SMALL, **change)), hot, kinematics=False)


def test_self_intersecting_path_is_rejected(tmp_path, hot):
    (tmp_path / "eight.csv").write_text("0,0\n20,20\n20,0\n0,20\n")  # a bow tie
    with pytest.raises(ConfigError, match="intersects itself"):
        planner.plan_part(part_from(dict(SMALL, path={"kind": "polyline", "csv": "eight.csv"}), tmp_path), hot,
                          kinematics=False)
    (tmp_path / "bad.csv").write_text("x,y\n0,0\n1,oops\n")
    with pytest.raises(ConfigError, match="line 3"):
        planner.plan_part(part_from(dict(SMALL, path={"kind": "polyline", "csv": "bad.csv"}), tmp_path), hot,
                          kinematics=False)


def test_unreachable_points_are_flagged_by_layer_and_point(hot):
    plan = planner.plan_part(part_from(dict(SMALL, placement={"offset_mm": [-900.0, 0.0, 0.0]})), hot, ik_retries=1)
    s = plan.summary()
    assert s["unreachable_points"] > 0
    assert not plan.reachable.all()
    assert any(p.startswith("layer 0 point") and "MA2010" in p for p in plan.problems(limit=5))
    ok = planner.plan_part(part_from(SMALL), hot)
    assert ok.reachable.all() and ok.summary()["unreachable_points"] == 0


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(REPO / "python" / "supervisor"), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "arcloop", *args], capture_output=True, text=True, env=env,
                          cwd=REPO, timeout=120)


def test_plan_cli_json_and_plot(tmp_path):
    out = tmp_path / "p"
    r = run_cli("plan", str(PART45), "--process", str(COLD), "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in ("layers", "segments_per_layer", "layer_angle_deg", "point_of_rotation_mm", "dh_min_mm", "dh_max_mm",
                "v_nom_min_mm_s", "v_nom_max_mm_s"):
        assert key in s
    assert s["angled_layers"] == 106 and s["segments_per_layer"] == 50
    assert s["v_nom_min_mm_s"] == pytest.approx(9.2, abs=0.1) and s["v_nom_max_mm_s"] == pytest.approx(15.0, abs=0.05)
    assert (out / "plan.npz").exists() and (out / "plan.csv").exists() and not (out / "heights.png").exists()
    plan = planner.Plan.load(out / "plan.npz")
    assert plan.n_layers == s["layers"]
    rows = (out / "plan.csv").read_text().splitlines()
    assert len(rows) == 1 + s["layers"] * 51
    r = run_cli("plan", str(PART45), "--process", str(HOT), "--out", str(out), "--plot", "--no-kinematics")
    assert r.returncode == 0, r.stderr
    assert (out / "heights.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = run_cli("plan", str(PART45), "--process", str(tmp_path / "missing.yaml"), "--out", str(out))
    assert r.returncode != 0 and "missing.yaml" in r.stderr


def test_flattened_height_of_a_segments_middle_is_its_planned_height():
    """The daemon measures a segment as the mean of flattened heights along it (Plan.flatten_height's
    convention, the core's PolarFlattening): the middle of segment k of layer i must have height h_d[i, k],
    and points inside the base keep their z."""
    from arcloop.plan.planner import load_part, plan_part
    from arcloop.config.process import load_process

    plan = plan_part(load_part(REPO / "config" / "parts" / "bent_tube_45.yaml"),
                     load_process(REPO / "config" / "process" / "er4043_160ipm_hot.yaml"), kinematics=False)
    P = plan.p_P[1:]
    middle = 0.5 * (P[:, :-1] + P[:, 1:])                            # [L-1, N, 3]
    np.testing.assert_allclose(plan.flatten_height(middle), plan.h_d[1:], atol=1e-6)
    rng = np.random.default_rng(7)
    below = np.c_[rng.uniform(-25, 25, 50), rng.uniform(-25, 25, 50), rng.uniform(0, 3.9, 50)]  # inside the base
    np.testing.assert_array_equal(plan.flatten_height(below), below[:, 2])
    assert plan.flatten_height(middle[3, 7]).shape == ()
