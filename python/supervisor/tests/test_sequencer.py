"""The sequencer's safety rules, around fakes of the controller and the daemon (the real ones are
exercised end to end in test_build_e2e.py): nothing is sent when a job does not validate or the
daemon is gone, an uncertified speed profile is never sent, missing heights pause the build."""
from __future__ import annotations

import numpy as np
import pytest

from arcloop.loop.store import BuildStore
from arcloop.loop.sequencer import Paused, Sequencer
from arcloop.loop.settings import LoopSettings

N = 6


class Plan:
    layers = 3

    def layer(self, i):
        return {"h_d": np.full(N, 4.0 + 1.6 * i), "dh_nom": np.full(N, 1.6), "v_nom": np.full(N, 7.0),
                "direction": 1, "geometry": {}}


class Written:
    def __init__(self, i):
        self.main = f"P_L{i:03d}"
        self.files = {f"{self.main}.JBI": "/JOB\r\nEND\r\n"}
        self.segment_lines = [(self.main, k + 3) for k in range(N)]


class Controller:
    def __init__(self):
        self.uploaded, self.started = [], []

    def upload(self, files):
        self.uploaded.append(sorted(files))

    def run_job(self, name, timeout_s):
        self.started.append(name)


class Daemon:
    def __init__(self, heights_of=None, answer=None):
        self.is_alive = True
        self.heights_of = heights_of or (lambda i: np.full(N, 4.0 + 1.6 * i + 0.1))
        self.answer = answer
        self.requests = []

    def alive(self):
        return self.is_alive

    def begin_layer(self, spec):
        return {"armed": spec["layer"]}

    def speed_plan(self, req):
        self.requests.append(req)
        return self.answer or {"v": [8.0] * N, "converged": True, "status": "solved", "objective": 0.0,
                               "kkt_residual": 0.0, "iterations": 3}

    def heights(self, i, timeout_s):
        h = self.heights_of(i)
        return {"layer": i, "height_mm": [None if not np.isfinite(x) else float(x) for x in h],
                "count": [5] * N, "spread_mm": [0.1] * N}


def _store(tmp_path):
    store = BuildStore.create(tmp_path / "b.sqlite", {})
    p = Plan()
    store.save_plan(np.vstack([p.layer(i)["h_d"] for i in range(3)]), np.full((3, N), 1.6), np.full((3, N), 7.0),
                    np.ones(3))
    return store


SETTINGS = LoopSettings(mode="closed", a=-0.37, b=1.215, v_min_mm_s=3.0, v_max_mm_s=17.0)


def test_closed_loop_sends_corrected_targets_and_completes(tmp_path):
    store, ctl, d = _store(tmp_path), Controller(), Daemon()
    seq = Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i))
    assert seq.run() == "complete"
    assert ctl.started == ["P_L000", "P_L001", "P_L002"]
    # layer 1's target = nominal 1.6 minus the measured error +0.1 of layer 0
    np.testing.assert_allclose(d.requests[0]["dh_target"], np.full(N, 1.5))
    np.testing.assert_allclose(store.layer(1).v_cmd, np.full(N, 8.0))


def test_a_job_that_fails_validation_is_never_sent(tmp_path):
    store, ctl = _store(tmp_path), Controller()

    def write_job(i, pl, v):
        raise Paused(f"layer {i}: the job does not validate, nothing was sent")

    with pytest.raises(Paused, match="does not validate"):
        Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, write_job).run()
    assert ctl.uploaded == [] and ctl.started == []
    assert store.layer(0).state == "planned"
    assert store.events("pause")


def test_no_job_starts_while_the_daemon_is_gone(tmp_path):
    store, ctl, d = _store(tmp_path), Controller(), Daemon()
    d.is_alive = False
    with pytest.raises(Paused, match="daemon is gone"):
        Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i)).run()
    assert ctl.started == []


def test_an_unconverged_or_out_of_bounds_profile_falls_back_to_nominal(tmp_path):
    store, ctl = _store(tmp_path), Controller()
    d = Daemon(answer={"v": [25.0] * N, "converged": False, "status": "max_iterations"})
    Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i)).run()
    np.testing.assert_allclose(store.layer(1).v_cmd, np.full(N, 7.0))
    assert [e["layer"] for e in store.events("solver_fallback")] == [1, 2]


def test_missing_heights_beyond_the_limit_pause_after_recording_the_layer(tmp_path):
    store, ctl = _store(tmp_path), Controller()
    d = Daemon(heights_of=lambda i: np.array([4.1, np.nan, np.nan, 4.1, 4.1, 4.1]))
    with pytest.raises(Paused, match="2 of 6 segments have no height"):
        Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i)).run()
    assert store.layer(0).state == "complete" and store.layer(1).state == "planned"
    assert np.isnan(store.heights(0)["height_mm"][1])
