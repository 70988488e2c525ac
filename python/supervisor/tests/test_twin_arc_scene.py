"""The twin camera's frame geometry in one core call (core.TwinArcScene) against the NumPy reference it
replaced (TwinCell._arc_point_reference: forward kinematics, the flattening and the axis Newton call by
call), on the demonstration tube's planned joint states, the plant's surface and the drawn hand-eye."""
from __future__ import annotations

import numpy as np
import pytest

from arcloop.config.cell import load_cell_config
from arcloop.config.process import load_process
from arcloop.plan import planner
from arcloop.twin.cell import TwinCell, TwinSettings
from arcloop.twin.plant import default_plant_params
from arcloop.util.paths import REPO


@pytest.fixture(scope="module")
def cell():
    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    c = TwinCell(load_cell_config(REPO / "config/cell.yaml"), plan, default_plant_params(), None, None,
                 TwinSettings(seed=5))
    yield c
    c.emu.stop()


def test_the_core_arc_point_is_the_reference_one(cell):
    assert cell._arc_scene is not None and cell.truth.scene.reflection > 0
    plan, rng = cell.plan, np.random.default_rng(2)
    n = plan.n_segments
    heights = np.asarray(plan.h_d[3], float)
    worst = 0.0
    mirrors = surfaces = 0
    for k in range(300):
        layer = int(rng.integers(1, plan.n_layers))
        seg = int(rng.integers(0, n))
        w = rng.random()
        rq = (1 - w) * plan.q_robot[layer, seg] + w * plan.q_robot[layer, seg + 1] + rng.normal(0, 2e-3, 6)
        sq = (1 - w) * plan.q_pos[layer, seg] + w * plan.q_pos[layer, seg + 1]
        cq = plan.q_camera[layer] + rng.normal(0, 1e-3, 6)
        X_FC = cell._camera_on_flange(layer)
        on_surface = k % 5 != 0
        above = float(rng.uniform(0.5, 4.0))
        # the true surface (10 samples a segment) most of the time, else the planned heights only
        surface = None if k % 7 == 0 else (np.repeat(np.asarray(plan.h_d[layer], float), 10)
                                           + rng.normal(0, 0.4, 10 * n))
        surfaces += surface is not None and on_surface
        args = (rq, sq, cq, X_FC, on_surface, above, layer, seg, surface, heights)
        got, got_m = cell._arc_point(*args)
        want, want_m = cell._arc_point_reference(*args)
        worst = max(worst, float(np.abs(got - want).max()))
        assert (got_m is None) == (want_m is None)
        if want_m is not None:
            mirrors += 1
            worst = max(worst, float(np.abs(got_m - want_m).max()))
    # both stop the Newton once the height is within 1e-6 mm: a last-bit difference may stop them one step
    # apart, so the points agree to ~1e-6 mm along the axis (1e-5 px on the sensor), not to the last bit
    assert worst < 1e-5, worst
    assert mirrors > 100 and surfaces > 100
    # the two parts of it that can be told apart: the surface changes the point, and no arc is the TCP
    layer, seg = 5, 20
    rq, sq, cq = plan.q_robot[layer, seg], plan.q_pos[layer, seg], plan.q_camera[layer]
    X_FC = cell._camera_on_flange(layer)
    flat = np.full(10 * n, float(plan.h_d[layer, seg]))
    a, _ = cell._arc_point(rq, sq, cq, X_FC, True, 2.0, layer, seg, flat, heights)
    b, _ = cell._arc_point(rq, sq, cq, X_FC, True, 2.0, layer, seg, flat + 1.0, heights)
    assert 0.5 < np.linalg.norm(b - a) < 2.0
    tcp, none = cell._arc_point(rq, sq, cq, X_FC, False, 2.0, layer, seg, flat, heights)
    X_WC = cell._core.forward_kinematics(cell.model, "ma1440", cq, frame="flange") @ X_FC
    p_T = cell._core.forward_kinematics(cell.model, "ma2010", rq)[:3, 3]
    np.testing.assert_allclose(tcp, (np.linalg.inv(X_WC) @ np.append(p_T, 1.0))[:3], atol=1e-9)
    assert none is None


def test_the_core_arc_scene_refuses_bad_input(cell):
    from arcloop import core

    with pytest.raises(ValueError, match="surface \\(M,\\) and chord \\(N \\+ 1, 3\\) expected"):
        cell._arc_scene.compute(np.zeros(6), np.zeros(2), np.zeros(6), np.eye(4), True, 1.0, 0, np.zeros(10),
                                np.zeros((3, 2)), False, 5.0, False)
    with pytest.raises(ValueError, match="axis_dir must not be zero"):
        core.TwinArcScene(cell.model, np.eye(4), np.zeros(3), np.zeros(3), 0.1, 4.0)
    # a joint vector of the wrong size: NaNs, no throw (the per-frame path)
    p, m = cell._arc_scene.compute(np.zeros(5), np.zeros(2), np.zeros(6), np.eye(4), False, 1.0, 0, None,
                                         None, False, 5.0, False)
    assert np.isnan(p).all() and m is None
