"""The daemon's speed-plan queryable answers like arcloop.core.solve_speed_profile, and
refuses bad requests with an error naming the field."""
from __future__ import annotations

import numpy as np
import pytest

from arcloop import core
from arcloop.bus.keys import Keys
from arcloop.bus.session import get_json
from arcloop.daemon.process import DaemonProcess


def test_speed_plan_query_matches_the_core_solver_and_errors_name_fields(cell_files, client_session):
    keys = Keys(cell_files["cell"])
    rng = np.random.default_rng(3)
    dh = 1.486 + (1.859 - 1.486) * rng.random(48) + 0.2 * rng.standard_normal(48)
    req = {"dh_target": dh.tolist(), "a": -0.37, "b": 1.215, "v_min": 3.0, "v_max": 17.0, "beta": 0.11}
    with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session):
        ans = get_json(client_session, keys.speed_plan, payload=req)[0]
        ref = core.solve_speed_profile(dh, -0.37, 1.215, 3.0, 17.0, 0.11)
        assert ans["converged"] is True and ans["status"] == "solved"
        np.testing.assert_allclose(ans["v"], ref.v, rtol=1e-9, atol=1e-9)
        assert ans["objective"] == pytest.approx(ref.objective, rel=1e-12)
        assert ans["kkt_residual"] <= 1e-8
        v = np.asarray(ans["v"])
        assert np.all((v >= 3.0) & (v <= 17.0))
        assert sorted(ans["active_lower"] + ans["active_upper"]) == sorted(
            list(np.asarray(ref.active_lower)) + list(np.asarray(ref.active_upper)))
        for bad, field in [({**req, "a": 0.3}, "'a'"), ({**req, "v_min": 20.0}, "v_min"),
                           ({k: v for k, v in req.items() if k != "b"}, "'b'"),
                           ({**req, "weights": [1.0] * 3}, "'weights' has 3 values")]:
            with pytest.raises(RuntimeError, match=field):
                get_json(client_session, keys.speed_plan, payload=bad)
        with pytest.raises(RuntimeError, match="not JSON"):
            get_json(client_session, keys.speed_plan, payload=b"{nope")


def test_speed_plan_and_layer_queries_past_the_size_limits_are_refused(cell_files, client_session):
    """100,000 segments at most (cpp/include/arcloop/daemon/message_limits.h), 16 MiB a query: a bigger
    request is answered with an error before it is solved or armed, and the daemon answers after it."""
    keys = Keys(cell_files["cell"])
    n = 100_001
    req = {"dh_target": [1.6] * n, "a": -0.37, "b": 1.215, "v_min": 3.0, "v_max": 17.0, "beta": 0.11}
    layer = {"layer": 1, "job": "L001", "segment_lines": [["L001", 3]] * n, "axis_point_mm": [0, 0, 0],
             "axis_dir": [0, 1, 0], "layer_angle_rad": 0.0, "base_thickness_mm": 4.0,
             "X_SP": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}
    with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session):
        with pytest.raises(RuntimeError, match="'dh_target' has 100001 segments, more than the limit of 100000"):
            get_json(client_session, keys.speed_plan, payload=req)
        with pytest.raises(RuntimeError, match="'segment_lines' has 100001 segments, more than the limit of 100000"):
            get_json(client_session, keys.daemon_layer, payload=layer)
        with pytest.raises(RuntimeError, match=r"speed request: the request is 16777217 bytes, more than the limit"):
            get_json(client_session, keys.speed_plan, payload=b" " * ((16 << 20) + 1))
        ok = get_json(client_session, keys.speed_plan, payload={**req, "dh_target": [1.6] * 48})[0]
        assert ok["status"] == "solved"
        st = get_json(client_session, keys.daemon_status)[0]
        assert st["speed_queries"] == 3 and st["speed_plans"] == 1 and st["layer_queries"] == 1
