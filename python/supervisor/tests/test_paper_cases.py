"""The published study's four cases against the calibrated twin: the character of the real runs
and their figures (docs/process.md, real data: OH final 10.55 mm, CC 1.18 mm, CH 0.57 mm).

The in-process loop (``--in-process``) is checked on the full tube; the real loop (the default:
``arcloop build --cell twin`` per case, daemon + twin cell + supervisor) on a shortened part,
against each case's build store read back independently with sqlite3.
"""
from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from arcloop.cli import main
from arcloop.experiments.inprocess import InProcessCell
from arcloop.experiments.paper_cases import CASES, planned_tube, run_case
from arcloop.twin.calibrate import per_layer_rmse, read_run
from arcloop.twin.plant import COLD, HOT, Plant, default_plant_params
from conftest import FIXTURES

FIX = FIXTURES / "rpi_bent_tube"
REAL = {"OH": 10.55, "CC": 1.18, "CH": 0.57}


@pytest.fixture(scope="module")
def full():
    """All four cases on the full 105-layer tube (about 3 s)."""
    return {c: run_case(c, layers=105, seed=i) for i, c in enumerate(CASES)}


def test_planned_tube_matches_the_lab_geometry():
    plan = planned_tube(10)
    assert np.degrees(plan.theta_rad) == pytest.approx(0.42743, abs=1e-4)
    assert plan.dh_nom.max() == pytest.approx(1.859, abs=2e-3) and plan.dh_nom.min() == pytest.approx(1.486, abs=2e-3)
    # the same envelope as the real open-loop build (its speeds are f_hot^-1 of the lab's increments,
    # 48 segments where the planner has 50): the same extremes and mean
    oh = read_run(FIX / "open_loop_hot_model.csv")
    real_dh = HOT.dh(oh.speed[0])
    assert real_dh.max() == pytest.approx(plan.dh_nom.max(), abs=0.01)
    assert real_dh.min() == pytest.approx(plan.dh_nom.min(), abs=0.01)
    assert real_dh.mean() == pytest.approx(plan.dh_nom.mean(), abs=0.01)


def test_in_process_daemon_solves_with_the_core_optimizer_against_closed_form():
    """Unconstrained, no smoothing: the in-process speed plan is the model's inverse; bounded, within bounds."""
    from arcloop.loop.control_law import corrected_targets, speed_request

    plan = planned_tube(2)
    cell = InProcessCell(Plant(default_plant_params(), plan.n_segments, plan.segment_length_mm), plan, 0.0)
    n = plan.n_segments
    target = np.linspace(1.5, 1.9, n)
    t = corrected_targets(target, np.zeros(n))
    ans = cell.speed_plan(speed_request(t, np.full(n, 8.0), COLD.a, COLD.b, 0.5, 50.0, 0.0))
    assert ans["converged"]
    np.testing.assert_allclose(ans["v"], COLD.speed(target), rtol=1e-4)
    ans2 = cell.speed_plan(speed_request(t, COLD.speed(target), COLD.a, COLD.b, 3.0, 17.0, 0.11))
    assert np.all(np.asarray(ans2["v"]) >= 3.0) and np.all(np.asarray(ans2["v"]) <= 17.0)


def test_in_process_case_runs_the_real_sequencer_and_records_every_layer():
    """run_case drives arcloop.loop.sequencer.Sequencer: layer 1 nominal, then corrected speeds."""
    r = run_case("CH", layers=6, seed=3)
    assert r.rmse_mm.shape == (6,) and r.speeds.shape == (6, 50)
    plan = planned_tube(6)
    np.testing.assert_allclose(r.speeds[0], np.clip(HOT.speed(plan.dh_nom), 3.0, 17.0))
    assert not np.allclose(r.speeds[1], r.speeds[0])
    assert np.all((r.speeds >= 3.0 - 1e-9) & (r.speeds <= 17.0 + 1e-9))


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
    """Final-layer RMS error against the real runs' figures (docs/process.md, real data)."""
    assert full["OH"].rmse_mm[-1] == pytest.approx(REAL["OH"], rel=0.25)
    assert full["CC"].rmse_mm[-1] == pytest.approx(REAL["CC"], abs=0.5)
    assert full["CH"].rmse_mm[-1] == pytest.approx(REAL["CH"], abs=0.5)
    # and the fixtures are the real runs these figures come from
    for name, short in (("open_loop_hot_model", "OH"), ("closed_loop_cold_model", "CC"),
                        ("closed_loop_hot_model", "CH")):
        assert per_layer_rmse(read_run(FIX / f"{name}.csv").error)[-1] == pytest.approx(REAL[short], abs=0.01)


def test_paper_cases_command_writes_summary_and_plot(tmp_path):
    out = tmp_path / "pc"
    assert main(["experiment", "paper-cases", "--in-process", "--out", str(out), "--layers", "12"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == set(CASES)
    for c, s in summary.items():
        assert set(s) == {"max_rmse_mm", "final_rmse_mm", "layers"} and s["layers"] == 12
        assert s["max_rmse_mm"] >= s["final_rmse_mm"] > 0
    png = (out / "rmse_per_layer.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert main(["experiment", "paper-cases", "--out", str(out), "--cases", "XX"]) == 2
    assert main(["experiment", "paper-cases", "--out", str(out), "--plant", "x.yaml"]) == 2   # real loop: no --plant
    assert main(["experiment", "paper-cases", "--out", str(out), "--part", str(tmp_path / "none.yaml")]) == 2


def _store_figures(db: Path) -> dict:
    """Independent read of a build store: per completed layer, the RMS of its measured errors."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        meta = {k: json.loads(v) for k, v in con.execute("SELECT key, value FROM meta")}
        done = [r[0] for r in con.execute("SELECT layer FROM layers WHERE state = 'complete' ORDER BY layer")]
        rmse = []
        for layer in done:
            e = [r[0] for r in con.execute("SELECT error_mm FROM heights WHERE layer = ? AND error_mm IS NOT NULL",
                                           (layer,))]
            rmse.append(math.sqrt(sum(x * x for x in e) / len(e)))
        rows = con.execute("SELECT layer, v_cmd, solver FROM layers WHERE state = 'complete' ORDER BY layer").fetchall()
        nominal = {r[0]: json.loads(r[1]) for r in con.execute("SELECT layer, v_nom FROM plan_layers")}
    finally:
        con.close()
    return {"meta": meta, "layers": done, "rmse": rmse, "solver": {r[0]: json.loads(r[2]) for r in rows},
            "v_cmd": {r[0]: json.loads(r[1]) for r in rows}, "v_nom": nominal}


def test_real_loop_four_cases_on_a_shortened_part(tmp_path):
    """The default runs every case through `arcloop build --cell twin` (real daemon, twin cell, Zenoh, DX200)."""
    out = tmp_path / "real"
    layers = 4
    assert main(["experiment", "paper-cases", "--out", str(out), "--layers", str(layers),
                 "--time-scale", "150"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary) == list(CASES)
    expect = {"OC": ("open", "cold"), "OH": ("open", "hot"), "CC": ("closed", "cold"), "CH": ("closed", "hot")}
    for c, s in summary.items():
        assert set(s) <= {"max_rmse_mm", "final_rmse_mm", "true_max_rmse_mm", "true_final_rmse_mm", "layers", "paused"}
        assert {"max_rmse_mm", "final_rmse_mm", "true_max_rmse_mm", "true_final_rmse_mm", "layers"} <= set(s)
        report = json.loads((out / c / "report.json").read_text())
        store = _store_figures(out / c / "build.sqlite")
        # the case is the build it says it is
        assert store["meta"]["mode"] == expect[c][0] and expect[c][1] in store["meta"]["model_name"]
        assert store["meta"]["options"]["layers"] == layers and store["meta"]["options"]["cell"] == "twin"
        # summary.json = the case's report.json = its build store
        assert s["layers"] == report["completed_layers"] == len(store["layers"])
        assert s["final_rmse_mm"] == report["final_rmse_mm"]
        assert s["max_rmse_mm"] == report["max_rmse_mm"]
        assert s["true_final_rmse_mm"] == report["true_final_rmse_mm"] and s["true_max_rmse_mm"] == report["true_max_rmse_mm"]
        assert s["final_rmse_mm"] == pytest.approx(store["rmse"][-1], rel=1e-12)
        assert s["max_rmse_mm"] == pytest.approx(max(store["rmse"]), rel=1e-12)
        if "paused" in s:     # a pause is recorded with the layers done so far
            assert s["paused"] in report["pauses"] and s["layers"] < layers
        else:
            assert s["layers"] == layers and not report["pauses"]
        assert 0 < s["final_rmse_mm"] < 5.0
        # open loop sends the plan's nominal speeds; closed loop the daemon's solved ones after the first layer
        for layer in store["layers"][1:]:
            if expect[c][0] == "open":
                assert store["v_cmd"][layer] == pytest.approx(store["v_nom"][layer])
            else:
                assert store["solver"][layer]["source"] in ("daemon speed service", "nominal (solver fallback)")
        assert (out / c / "run" / "arcloopd.log").is_file()
    png = (out / "rmse_per_layer.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    # a second run into the same folder would weld over the recorded builds: refused
    assert main(["experiment", "paper-cases", "--out", str(out), "--layers", "2"]) == 2


def test_a_paused_case_is_recorded_not_failed(tmp_path, monkeypatch):
    """Exit 3 from a build (the stand-off limit of an open-loop case): the layers so far and the reason."""
    import arcloop.loop.build

    reason = "layer 30: torch-to-work distance 25.3 mm is past the stand-off limit 25.0 mm"

    class PausingBuild:
        def __init__(self, opts, resume):
            self.opts = opts

        def run(self):
            paused = self.opts.loop["mode"] == "open" and self.opts.model == "cold"
            rep = {"completed_layers": 3 if paused else 4, "max_rmse_mm": 2.5, "final_rmse_mm": 2.0,
                   "true_max_rmse_mm": 2.75, "true_final_rmse_mm": 2.25,
                   "layers": [], "pauses": [reason] if paused else []}
            self.opts.out.mkdir(parents=True, exist_ok=True)
            (self.opts.out / "report.json").write_text(json.dumps(rep))
            return 3 if paused else 0

    monkeypatch.setattr(arcloop.loop.build, "Build", PausingBuild)
    out = tmp_path / "p"
    assert main(["experiment", "paper-cases", "--out", str(out), "--layers", "4"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    true = {"true_max_rmse_mm": 2.75, "true_final_rmse_mm": 2.25}
    assert summary["OC"] == {"max_rmse_mm": 2.5, "final_rmse_mm": 2.0, **true, "layers": 3, "paused": reason}
    for c in ("OH", "CC", "CH"):
        assert summary[c] == {"max_rmse_mm": 2.5, "final_rmse_mm": 2.0, **true, "layers": 4}


@pytest.mark.parametrize("pause", [True, False])
def test_standoff_pauses_or_is_recorded(tmp_path, pause):
    """The sequencer's stand-off rule: pause (default), or with pause_on_standoff=False a 'standoff' event
    and the build goes on (what `paper-cases --through-standoff` asks of `arcloop build`)."""
    from types import SimpleNamespace

    from arcloop.loop.sequencer import Paused, Sequencer
    from arcloop.loop.settings import LoopSettings
    from arcloop.loop.store import BuildStore

    n, layers = 5, 4
    store = BuildStore.create(tmp_path / "build.sqlite", {"mode": "open"})
    h_d = np.outer(np.arange(1, layers + 1), np.full(n, 1.5))
    store.save_plan(h_d, np.full((layers, n), 1.5), np.full((layers, n), 7.0), np.ones(layers, int))
    plan = SimpleNamespace(layers=layers, layer=lambda i: {"h_d": h_d[i], "dh_nom": np.full(n, 1.5),
                                                           "v_nom": np.full(n, 7.0), "direction": 1})
    from arcloop.loop.job_watch import JobVerdict

    controller = SimpleNamespace(prepare=lambda: None, upload=lambda files: None,
                                 stop=lambda: {"commands": [], "confirmed": True},
                                 run_job=lambda name, end, timeout_s, health=None, wake=None: JobVerdict(name, True))
    daemon = SimpleNamespace(alive=lambda: True, begin_layer=lambda msg: None, wait_heights=lambda i, timeout: True,
                             heights=lambda i, timeout: {"layer": i, "job": f"P_L{i:03d}",
                                                          "height_mm": (h_d[i] - 2.0).tolist(), "count": [5] * n})
    flagged = {1, 2}
    twin = SimpleNamespace(part_state=lambda: b"", standoff=lambda i: (26.0, 25.0) if i in flagged else None)
    job = "/JOB\r\n//NAME P\r\n//POS\r\n///NPOS 0,0,0,0,0,0\r\n//INST\r\n///ATTR SC,RW\r\n///GROUP1 RB1\r\nNOP\r\nEND\r\n"

    def write_job(i, pl, v):
        return SimpleNamespace(main=f"P_L{i:03d}", files={f"P_L{i:03d}.JBI": job}, segment_lines=[])

    settings = LoopSettings(mode="open", a=-0.37, b=1.215, v_min_mm_s=3.0, v_max_mm_s=17.0,
                            pause_on_standoff=pause)
    seq = Sequencer(store, plan, controller, daemon, settings, write_job, twin=twin)
    if pause:
        with pytest.raises(Paused, match="stand-off"):
            seq.run()
        assert [r.layer for r in store.layers() if r.state == "complete"] == [0, 1]   # the flagged layer is kept
        assert [e["layer"] for e in store.events("pause")] == [1]
        assert [(e["layer"], e["data"]["source"]) for e in store.events("standoff")] == [(1, "twin")]
    else:
        assert seq.run() == "complete"
        assert all(r.state == "complete" for r in store.layers())
        ev = store.events("standoff")
        assert [e["layer"] for e in ev] == sorted(flagged)
        assert all(e["data"] == {"source": "twin", "ctwd_max_mm": 26.0, "limit_mm": 25.0} for e in ev)
        assert not store.events("pause")
    store.close()
