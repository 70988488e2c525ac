"""The sequencer's safety rules, around fakes of the controller and the daemon (the real ones are
exercised end to end in test_build_e2e.py and test_faults_e2e.py): nothing is sent when a job does
not validate or the daemon is gone, an uncertified speed profile is never sent, missing heights
pause the build, every pause stops the robot, a job that did not run to its END is not welded."""
from __future__ import annotations

import numpy as np
import pytest

from arcloop.config.cell import SafetyConfig
from arcloop.loop.job_watch import JobVerdict
from arcloop.loop.store import BuildStore
from arcloop.loop.sequencer import Paused, Sequencer
from arcloop.loop.settings import LoopSettings

N = 6


class Plan:
    layers = 3

    def layer(self, i):
        return {"h_d": np.full(N, 4.0 + 1.6 * i), "dh_nom": np.full(N, 1.6), "v_nom": np.full(N, 7.0),
                "direction": 1, "geometry": {}}


def _job_text(name: str) -> str:
    return (f"/JOB\r\n//NAME {name}\r\n//POS\r\n///NPOS 0,0,0,0,0,0\r\n//INST\r\n///DATE 2026/01/01 00:00\r\n"
            "///ATTR SC,RW\r\n///GROUP1 RB1\r\nNOP\r\nTIMER T=1.00\r\nEND\r\n")


class Written:
    def __init__(self, i, camera=False):
        self.main = f"P_L{i:03d}"
        self.files = {f"{self.main}.JBI": _job_text(self.main)}
        self.camera_job = f"P_C{i:03d}" if camera else None
        if camera:
            self.files[f"{self.camera_job}.JBI"] = _job_text(self.camera_job)
        self.segment_lines = [(self.main, k + 3) for k in range(N)]


class Controller:
    """Runs every job to its END (line 2 of _job_text) unless ``fail`` says otherwise for a job."""

    def __init__(self, fail=None):
        self.uploaded, self.started, self.stops, self.log = [], [], [], []
        self.fail = fail or {}
        self.end_lines = []

    def prepare(self):
        self.log.append("prepare")

    def upload(self, files):
        self.uploaded.append(sorted(files))

    def run_job(self, name, end_line, timeout_s, health=None, wake=None):
        self.wakes = getattr(self, "wakes", []) + [(name, wake)]
        self.started.append(name)
        self.end_lines.append(end_line)
        self.log.append(f"run {name}")
        what = self.fail.get(name)
        if isinstance(what, BaseException):
            raise what
        if what is not None:
            return JobVerdict(job=name, ok=False, reason=what, saw_running=True, was_running=True)
        problem = health(True) if health is not None else None
        if problem:
            return JobVerdict(job=name, ok=False, reason=problem, saw_running=True, was_running=True)
        return JobVerdict(job=name, ok=True, saw_running=True, end_line=end_line, last_job=name, last_line=end_line)

    def stop(self):
        self.stops.append(True)
        self.log.append("stop")
        return {"commands": [{"command": "HOLD 1", "reply": "0000", "ok": True},
                             {"command": "SVON 0", "reply": "0000", "ok": True}], "confirmed": True}


class Daemon:
    def __init__(self, heights_of=None, answer=None):
        self.is_alive = True
        self.heights_of = heights_of or (lambda i: np.full(N, 4.0 + 1.6 * i + 0.1))
        self.answer = answer
        self.requests = []

    def alive(self):
        return self.is_alive

    def begin_layer(self, spec):
        self.armed = getattr(self, "armed", []) + [spec["layer"]]
        return {"armed": spec["layer"]}

    def speed_plan(self, req):
        self.requests.append(req)
        return self.answer or {"v": [8.0] * N, "converged": True, "status": "solved", "objective": 0.0,
                               "kkt_residual": 0.0, "iterations": 3}

    def wait_heights(self, i, timeout_s):
        self.waited = getattr(self, "waited", []) + [(i, timeout_s)]
        return True

    def heights(self, i, timeout_s):
        h = self.heights_of(i)
        return {"layer": i, "job": f"P_L{i:03d}", "height_mm": [None if not np.isfinite(x) else float(x) for x in h],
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
    # layer 1's target = nominal 1.6 minus K = 1.1 (arcloop's gain) times the measured error +0.1 of layer 0
    np.testing.assert_allclose(d.requests[0]["dh_target"], np.full(N, 1.6 - 1.1 * 0.1))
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


def test_rays_that_miss_the_torch_axis_by_over_the_limit_pause_and_stop_the_robot(tmp_path):
    store, ctl = _store(tmp_path), Controller()

    class MissingDaemon(Daemon):
        def heights(self, i, timeout_s):
            return {**super().heights(i, timeout_s), "quality_median_mm": 2.4 if i == 0 else 6.3}

    with pytest.raises(Paused, match=r"layer 1: the camera's rays miss the torch axis by 6.3 mm \(median; limit 5 mm"):
        Sequencer(store, Plan(), ctl, MissingDaemon(), SETTINGS, lambda i, pl, v: Written(i)).run()
    assert store.layer(0).state == "complete" and store.layer(2).state == "planned"   # 2.4 mm: a layer as any
    assert ctl.stops and store.events("ray_miss")[0]["layer"] == 1


def test_a_heights_message_with_a_non_numeric_quality_median_is_refused():
    from arcloop.loop.heights_check import check_heights

    msg = {"layer": 3, "job": "P_L003", "height_mm": [1.0] * N, "quality_median_mm": "2.0"}
    assert "'quality_median_mm' must be a finite number" in check_heights(msg, 3, "P_L003", N)
    assert check_heights({**msg, "quality_median_mm": 2.0, "quality_gate_mm": None}, 3, "P_L003", N) is None


# ---- safe execution (issue 12) -------------------------------------------------------------------

def test_a_job_that_did_not_reach_its_end_is_aborted_not_welded_and_the_robot_is_stopped(tmp_path):
    store = _store(tmp_path)
    ctl = Controller(fail={"P_L001": "job P_L001 stopped at line 31 of 57 (its END is line 57)"})
    with pytest.raises(Paused, match=r"layer 1: weld job: job P_L001 stopped at line 31 of 57.*HOLD, servo off.*"
                                     r"recorded as aborted"):
        Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i)).run()
    assert store.layer(0).state == "complete" and store.layer(1).state == "aborted"
    assert ctl.end_lines == [2, 2]   # END is line 2 of the job text
    stop = store.events("controller_stop")
    assert len(stop) == 1 and stop[0]["layer"] == 1
    assert [c["command"] for c in stop[0]["data"]["commands"]] == ["HOLD 1", "SVON 0"]
    assert stop[0]["data"]["was_running"] is True
    assert "stopped at line 31" in store.abort_reason(1)


def test_an_aborted_layer_is_refused_on_a_real_cell_and_rewelded_with_the_option(tmp_path):
    store = _store(tmp_path)
    with pytest.raises(Paused):
        Sequencer(store, Plan(), Controller(fail={"P_L001": "alarm 4100 OVERRUN"}), Daemon(), SETTINGS,
                  lambda i, pl, v: Written(i)).run()
    ctl = Controller()
    with pytest.raises(Paused, match=r"layer 1 did not finish \(layer 1: weld job: alarm 4100 OVERRUN\).*"
                                     r"--reweld-aborted"):
        Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i)).run()
    assert ctl.started == [] and store.layer(1).state == "aborted"
    ctl = Controller()
    assert Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i),
                     reweld_aborted=True).run() == "complete"
    assert ctl.started == ["P_L001", "P_L002"] and store.events("reweld")[0]["layer"] == 1


def test_the_twin_rewelds_an_aborted_layer_without_asking(tmp_path):
    store = _store(tmp_path)
    twin = type("T", (), {"part_state": lambda self: b"state", "standoff": lambda self, i: None})()
    with pytest.raises(Paused):
        Sequencer(store, Plan(), Controller(fail={"P_L002": "held from the pendant"}), Daemon(), SETTINGS,
                  lambda i, pl, v: Written(i), twin=twin).run()
    assert store.twin_state() == (2, b"state")   # the partial layer's part is kept for the resume
    ctl = Controller()
    assert Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i), twin=twin).run() == "complete"
    assert ctl.started == ["P_L002"]


def test_a_second_ctrl_c_during_a_job_stops_the_robot_and_aborts_the_layer(tmp_path):
    store = _store(tmp_path)
    ctl = Controller(fail={"P_L000": KeyboardInterrupt()})
    with pytest.raises(Paused, match="second Ctrl-C"):
        Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i)).run()
    assert ctl.log[-1] == "stop" and store.layer(0).state == "aborted"


def test_an_unexpected_error_stops_the_robot_and_propagates(tmp_path):
    store = _store(tmp_path)
    ctl = Controller(fail={"P_L000": ZeroDivisionError("boom")})
    with pytest.raises(ZeroDivisionError):
        Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i)).run()
    assert ctl.stops and store.layer(0).state == "aborted"
    assert "ZeroDivisionError" in store.events("controller_stop")[0]["message"]


def test_the_daemon_lost_during_the_job_pauses_at_once(tmp_path):
    store, d = _store(tmp_path), Daemon()
    ctl = Controller()
    orig = ctl.run_job

    def run_job(name, end_line, timeout_s, health=None, wake=None):
        d.is_alive = False          # the daemon dies while the job runs
        return orig(name, end_line, timeout_s, health, wake)
    ctl.run_job = run_job
    with pytest.raises(Paused, match="layer 0: weld job: the daemon is gone"):
        Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i)).run()
    assert store.layer(0).state == "aborted" and ctl.stops


def test_the_camera_robot_moves_before_the_daemon_is_armed(tmp_path):
    store, ctl, d = _store(tmp_path), Controller(), Daemon()
    armed_at = []
    orig = d.begin_layer
    d.begin_layer = lambda spec: (armed_at.append(len(ctl.started)), orig(spec))[1]
    Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i, camera=True)).run()
    assert ctl.started[:2] == ["P_C000", "P_L000"] and armed_at == [1, 3, 5]


def test_a_failed_camera_move_pauses_before_anything_is_welded(tmp_path):
    store = _store(tmp_path)
    ctl = Controller(fail={"P_C001": "servo power went off during the job (emergency stop or safety circuit)"})
    with pytest.raises(Paused, match="camera robot job: servo power went off"):
        Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i, camera=True)).run()
    assert store.layer(1).state == "job_written" and "P_L001" not in ctl.started and ctl.stops


def test_the_measured_surface_too_low_pauses_before_the_next_layer(tmp_path):
    store, ctl = _store(tmp_path), Controller()
    low = np.full(N, 4.0 + 1.6)      # layer 1 planned at 5.6 mm
    low[4] -= 11.0                    # one segment 11 mm below the plan: CTWD 26 mm > 25 mm
    d = Daemon(heights_of=lambda i: low if i == 1 else np.full(N, 4.0 + 1.6 * i))
    with pytest.raises(Paused, match=r"layer 1: the torch would stand 26.0 mm from the measured surface at "
                                     r"segment 4 .* 25.0 mm \(the part is 11.0 mm below the plan there\)"):
        Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i)).run()
    ev = store.events("standoff")
    assert ev[0]["data"]["source"] == "measured" and ev[0]["data"]["max_segment"] == 4
    assert ctl.started == ["P_L000", "P_L001"] and store.layer(1).state == "complete"


def test_the_measured_surface_too_high_pauses_too(tmp_path):
    store, ctl = _store(tmp_path), Controller()
    d = Daemon(heights_of=lambda i: np.full(N, 4.0 + 1.6 * i) + (11.0 if i == 0 else 0.0))
    with pytest.raises(Paused, match="come within 4.0 mm of the measured surface"):
        Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i),
                  safety=SafetyConfig(ctwd_min_mm=5.0)).run()


def test_a_dry_run_welds_nothing_and_does_not_pause_on_missing_heights(tmp_path):
    store, ctl = _store(tmp_path), Controller()
    d = Daemon(heights_of=lambda i: np.full(N, np.nan))
    assert Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i), dry_run=True).run() == "complete"
    assert ctl.started == ["P_L000", "P_L001", "P_L002"]
    assert all(r.state == "complete" for r in store.layers())
    assert not store.events("standoff") and "dry run" in store.events("job_sent")[0]["message"]


class ForgedHeightsDaemon(Daemon):
    """Answers layer 1 with a forged heights message (``forge(msg)`` changes the real one)."""

    def __init__(self, forge):
        super().__init__()
        self.forge = forge

    def heights(self, i, timeout_s):
        msg = super().heights(i, timeout_s)
        return self.forge(msg) if i == 1 else msg


@pytest.mark.parametrize("forge, reason", [
    (lambda m: {**m, "height_mm": m["height_mm"][:2]}, "'height_mm' has 2 values, expected"),
    (lambda m: {**m, "height_mm": [float("nan")] * N}, r"'height_mm'\[0\] is nan"),
    (lambda m: {**m, "height_mm": ["3"] * N}, r"'height_mm'\[0\] is '3'"),
    (lambda m: {**m, "job": "P_L999"}, "'job' is 'P_L999', expected 'P_L001'"),
    (lambda m: {**m, "layer": 999}, "'layer' is 999, expected 1"),
    (lambda m: [1, 2], "expected a JSON object, got list"),
    (lambda m: {**m, "count": [-1] * N}, "'count' must hold non-negative integers"),
])
def test_a_bad_heights_message_pauses_its_layer_and_records_nothing(tmp_path, forge, reason):
    store, ctl = _store(tmp_path), Controller()
    seq = Sequencer(store, Plan(), ctl, ForgedHeightsDaemon(forge), SETTINGS, lambda i, pl, v: Written(i))
    with pytest.raises(Paused, match=r"layer 1: the heights message was refused \(" + reason):
        seq.run()
    assert seq.bad_messages == 1
    assert store.layer(1).state == "welded"            # on the part; its heights asked again on resume
    assert ctl.started == ["P_L000", "P_L001"]          # layer 2 was not started on a forged measurement
    bad = store.events("bad_message")
    assert [e["layer"] for e in bad] == [1] and bad[0]["message"].startswith("heights refused: ")
    # resumed with the daemon's true message, the layer completes and the build goes on
    seq2 = Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i))
    assert seq2.run() == "complete"
    assert ctl.started == ["P_L000", "P_L001", "P_L002"]


def test_a_fixed_wait_job_goes_with_its_layers_upload_and_runs_as_uploaded(tmp_path):
    """arcloop's interpass wait is known when the layer's job is written: it goes over the same upload as the
    weld and camera jobs, and is not sent again before it runs; a wait job whose text differs from what the
    layer uploaded (a rule that writes it only when it runs) is uploaded before it runs."""
    from arcloop.control.wait import InterpassWait

    class Store:
        def event(self, *a, **k):
            pass

    def wait_job(i, seconds):
        w = Written(i)
        w.main = f"P_W{i:03d}"
        w.files = {f"{w.main}.JBI": _job_text(w.main)}
        return w

    store, ctl = _store(tmp_path), Controller()
    seq = Sequencer(store, Plan(), ctl, Daemon(), SETTINGS, lambda i, pl, v: Written(i, camera=True),
                    before_weld=InterpassWait(60.0, wait_job, Store()))
    assert seq.run() == "complete"
    assert ctl.uploaded == [["P_C000.JBI", "P_L000.JBI"], ["P_C001.JBI", "P_L001.JBI", "P_W001.JBI"],
                            ["P_C002.JBI", "P_L002.JBI", "P_W002.JBI"]]
    assert ctl.started == ["P_C000", "P_L000", "P_C001", "P_W001", "P_L001", "P_C002", "P_W002", "P_L002"]

    # a rule without prepare(): its job is uploaded when it runs
    def late(i, run):
        if i > 0:
            run(i, wait_job(i, 5.0), "interpass wait")

    (tmp_path / "b").mkdir()
    store2, ctl2 = _store(tmp_path / "b"), Controller()
    assert Sequencer(store2, Plan(), ctl2, Daemon(), SETTINGS, lambda i, pl, v: Written(i),
                     before_weld=late).run() == "complete"
    assert ctl2.uploaded == [["P_L000.JBI"], ["P_L001.JBI"], ["P_W001.JBI"], ["P_L002.JBI"], ["P_W002.JBI"]]


def test_the_weld_jobs_watch_is_woken_by_the_daemons_heights_and_no_other_job(tmp_path):
    """The weld job's watch gets a wake that waits on the daemon's heights of that layer (the poll after the
    job's end comes when they are in); the camera job's watch gets none (its end is polled for)."""
    store, ctl, d = _store(tmp_path), Controller(), Daemon()
    Sequencer(store, Plan(), ctl, d, SETTINGS, lambda i, pl, v: Written(i, camera=True)).run()
    wakes = dict(ctl.wakes[:2])
    assert list(wakes) == ["P_C000", "P_L000"] and wakes["P_C000"] is None
    assert wakes["P_L000"](0.02) is True and d.waited == [(0, 0.02)]
    assert ctl.wakes[3][0] == "P_L001" and ctl.wakes[3][1](0.5) and d.waited[-1] == (1, 0.5)
