"""The layer-to-layer controllers (arcloop.control, docs/control.md): each piece against its closed
form, the lab controller's requests against the study's law, and one short in-process experiment."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from arcloop.control import make_controller
from arcloop.control.arcloop_law import ArcloopController, ArcloopGains, debias
from arcloop.control.base import LayerData
from arcloop.control.ilc import ilc_update, smooth_circular
from arcloop.control.rls import Rls, batch_least_squares
from arcloop.control.wait import InterpassWait
from arcloop.loop.control_law import corrected_targets, speed_request
from arcloop.loop.sequencer import Sequencer
from arcloop.loop.settings import LoopSettings
from arcloop.loop.store import BuildStore

from test_sequencer import N, Controller, Daemon, Plan, Written


def test_rls_with_forgetting_equals_the_weighted_batch_least_squares():
    rng = np.random.default_rng(3)
    theta0, P0, lam = np.array([-0.4, 1.5]), np.diag([0.05 ** 2, 0.3 ** 2]), 0.8
    rls = Rls.start(theta0, P0, lam)
    layers = []
    for j in range(7):
        lv = np.log(rng.uniform(3, 17, 12))
        Phi = np.column_stack([lv, np.ones(lv.size)])
        y = -0.3 * lv + 1.2 + 0.05 * j + 0.02 * rng.standard_normal(lv.size)   # a model that drifts
        layers.append((Phi, y))
        rls.forget()
        rls.update_batch(Phi, y)
        np.testing.assert_allclose(rls.theta, batch_least_squares(theta0, P0, lam, layers), rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="forgetting factor"):
        Rls.start(theta0, P0, 0.0)


def test_ilc_smoothing_and_update_against_hand_computed_values():
    r = np.array([4.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(smooth_circular(r), [2.0, 1.0, 0, 0, 0, 1.0])        # (1, 2, 1)/4, closed path
    r2 = np.array([4.0, np.nan, 0.0, 0.0, 0.0, 0.0])                                 # NaN left out, renormalised
    np.testing.assert_allclose(smooth_circular(r2), [8 / 3, np.nan, 0, 0, 0, 1.0])
    sharp = np.array([True, False, False, False, False, False])                     # the seam kept as it is
    np.testing.assert_allclose(smooth_circular(r, sharp), [4.0, 0, 0, 0, 0, 0])
    c = np.full(6, 0.5)
    expected = c + 0.25 * (np.nan_to_num(smooth_circular(r2)) - c)
    expected[1] = 0.5                                                       # not measured: kept
    np.testing.assert_allclose(ilc_update(c, r2, 0.25), expected)
    # a constant residual r is learnt as c_n = r (1 - (1 - g)^n)
    c = np.zeros(6)
    for _ in range(5):
        c = ilc_update(c, np.full(6, 0.2), 0.3)
    np.testing.assert_allclose(c, 0.2 * (1 - 0.7 ** 5))
    with pytest.raises(ValueError, match="ILC gain"):
        ilc_update(c, r, 1.5)


def _history(n_layers, a, b, c_true, v):
    """Layers whose measured increments are exactly exp(b + c_true) v^a."""
    h = np.zeros(v.size)
    out = [LayerData(0, 1, True, np.full(v.size, 5.0), h.copy(), h.copy())]
    for j in range(1, n_layers):
        h = h + np.exp(b + c_true) * v ** a
        out.append(LayerData(j, 1 if j % 2 else -1, False, v.copy(), h.copy(), np.zeros(v.size)))
    return out


def test_arcloop_learns_a_segment_deficit_and_asks_the_optimiser_for_more_there():
    n, a, b = 8, -0.37, 1.215
    v = np.full(n, 7.0)
    c_true = np.zeros(n)
    c_true[3] = np.log(0.8)            # this segment deposits 20 % less than the model says
    ctl = ArcloopController(a, b, 0.11, ArcloopGains(rls=False, ilc_gain=1.0, sharp_seam=False))
    hist = _history(6, a, b, c_true, v)
    theta, c, used = ctl.learn(hist, np.full(n, 1.6))
    assert used == 5
    np.testing.assert_allclose(c[1], smooth_circular(c_true), atol=1e-12)   # gain 1: the last smoothed residual
    req = ctl.request(6, {"dh_nom": np.full(n, 1.6), "direction": -1}, hist)
    np.testing.assert_allclose(req.targets.dh_target_mm, 1.6 * np.exp(-smooth_circular(c_true)), rtol=1e-12)
    np.testing.assert_allclose(req.goal_mm, 1.6)
    assert req.targets.dh_target_mm[3] > 1.6 * 1.1 and req.beta == 0.01


def test_debias_takes_the_seam_bias_off_the_first_and_last_segment_in_travel_order():
    n = 5
    fwd = LayerData(3, 1, False, np.full(n, 7.0), np.arange(n, dtype=float), np.full(n, 0.5))
    out = debias(fwd, 0.6, 1.8)
    np.testing.assert_allclose(out.height_mm, [0 - 0.6, 1, 2, 3, 4 - 1.8])
    np.testing.assert_allclose(out.error_mm, [0.5 - 0.6, 0.5, 0.5, 0.5, 0.5 - 1.8])
    rev = debias(dataclasses.replace(fwd, direction=-1), 0.6, 1.8)     # segment n-1 welded first
    np.testing.assert_allclose(rev.height_mm, [0 - 1.8, 1, 2, 3, 4 - 0.6])
    assert debias(fwd, 0.0, 0.0) is fwd


def test_arcloop_with_the_seam_bias_does_not_steer_the_seam_to_minus_the_bias():
    """A seam read high by the known bias is at its height: no correction there; without the bias
    the unity feedback would take the whole bias off the next increment."""
    n, a, b = 8, -0.37, 1.215
    dh = np.full(n, 1.6)
    err = np.zeros(n)
    err[0], err[-1] = 0.6, 1.8          # layer 5 ran forwards: segment 0 is its arc start
    hist = [LayerData(5, 1, False, np.full(n, 7.0), 10.0 + err, err)]
    gains = dict(rls=False, ilc=False, error_gain=1.0)
    with_bias = ArcloopController(a, b, 0.11, ArcloopGains(seam_bias_start_mm=0.6, seam_bias_stop_mm=1.8, **gains))
    without = ArcloopController(a, b, 0.11, ArcloopGains(**gains))
    pl = {"dh_nom": dh, "direction": -1}
    np.testing.assert_allclose(with_bias.request(6, pl, hist).targets.dh_target_mm, dh, atol=1e-12)
    np.testing.assert_allclose(without.request(6, pl, hist).targets.dh_target_mm[[0, -1]], [1.0, 0.08], atol=1e-12)


def test_the_process_yaml_seam_bias_reaches_the_arcloop_controller():
    from arcloop.config.process import load_process
    from arcloop.control import controller_params
    from arcloop.util.paths import CONFIG_DIR

    proc = load_process(CONFIG_DIR / "process" / "er4043_160ipm_cold.yaml")
    st = LoopSettings.resolve(proc, {"controller": "arcloop"})
    assert (st.seam_bias_start_mm, st.seam_bias_stop_mm) == (0.584, 1.757)
    assert controller_params(st) == {"seam_bias_start_mm": 0.584, "seam_bias_stop_mm": 1.757}
    assert controller_params(LoopSettings.resolve(proc, {"controller": "lab"})) == {}   # the study's law as it was


def test_a_seam_bias_past_10_mm_is_refused_naming_the_file_and_key(tmp_path):
    from arcloop.config.process import load_process
    from arcloop.config.schema import ConfigError
    from arcloop.util.paths import CONFIG_DIR

    data = yaml.safe_load((CONFIG_DIR / "process" / "er4043_160ipm_hot.yaml").read_text())
    data["seam_bias"]["arc_stop_mm"] = 17.5
    bad = tmp_path / "proc.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"proc\.yaml.*arc_stop_mm"):
        load_process(bad)


def test_arcloop_rls_recovers_a_wrong_model_from_exact_data():
    n = 12
    v = np.linspace(4.0, 12.0, n)
    ctl = ArcloopController(-0.46, 1.65, 0.11, ArcloopGains(ilc=False, rls_forgetting=1.0, rls_sigma_a=1e4,
                                                            rls_sigma_b=1e4))
    theta, _, _ = ctl.learn(_history(4, -0.37, 1.215, np.zeros(n), v), np.full(n, 1.6))
    np.testing.assert_allclose(theta, [-0.37, 1.215], atol=1e-6)   # a weak prior: the data's exact model


def test_lab_controller_sends_exactly_the_study_laws_request(tmp_path):
    settings = LoopSettings(mode="closed", controller="lab", a=-0.37, b=1.215, v_min_mm_s=3.0, v_max_mm_s=17.0)
    store = BuildStore.create(tmp_path / "b.sqlite", {})
    p = Plan()
    store.save_plan(np.vstack([p.layer(i)["h_d"] for i in range(3)]), np.full((3, N), 1.6), np.full((3, N), 7.0),
                    np.ones(3))
    errs = {0: np.array([0.1, -0.2, np.nan, 0.3, 0.0, -0.05]), 1: np.array([0.2, 0.1, -0.1, np.nan, 0.4, 0.0])}
    d = Daemon(heights_of=lambda i: p.layer(i)["h_d"] + errs.get(i, np.zeros(N)))
    assert Sequencer(store, p, Controller(), d, settings, lambda i, pl, v: Written(i)).run() == "complete"
    assert len(d.requests) == 2
    for k, req in enumerate(d.requests):   # layers 1 and 2: the old law on the stored errors, field for field
        e = store.heights(k)["error_mm"]
        np.testing.assert_allclose(e, errs[k], atol=1e-12)
        old = speed_request(corrected_targets(np.full(N, 1.6), e), np.full(N, 7.0), -0.37, 1.215, 3.0, 17.0, 0.11)
        assert req == old
    assert store.layer(2).v_cmd.tolist() == [8.0] * N


def test_interpass_wait_runs_a_validated_wait_job_before_every_layer_but_the_first(tmp_path):
    runs, events = [], []

    class Store:
        def event(self, kind, msg, layer=None, data=None):
            events.append((kind, layer, data["waited_s"]))

    wait = InterpassWait(45.0, lambda i, s: ("WAIT", i, s), Store())
    for i in range(3):
        wait(i, lambda i, job, what: runs.append((job, what)))
    assert runs == [(("WAIT", 1, 45.0), "interpass wait"), (("WAIT", 2, 45.0), "interpass wait")]
    assert events == [("interpass", 1, 45.0), ("interpass", 2, 45.0)]
    with pytest.raises(ValueError):
        InterpassWait(-1.0, lambda i, s: None, Store())


def test_make_controller_names_what_it_expects():
    assert make_controller("lab", -0.4, 1.6, 0.11).name == "lab"
    with pytest.raises(ValueError, match="expected one of"):
        make_controller("pid", -0.4, 1.6, 0.11)


def test_wrong_model_process_is_derived_at_run_time(tmp_path):
    from arcloop.experiments.controllers import derived_process
    from arcloop.loop.build import MODELS

    out = derived_process("cold", tmp_path)
    base, wrong = yaml.safe_load(MODELS["cold"].read_text()), yaml.safe_load(out.read_text())
    assert wrong["a"] == pytest.approx(1.3 * base["a"]) and wrong["b"] == pytest.approx(1.3 * base["b"])


def test_the_minus_30_percent_model_case_builds_with_a_process_derived_at_0_7(tmp_path):
    from arcloop.commands.experiment_controllers import _build_cmd
    from arcloop.experiments.controllers import ControllerCase
    from arcloop.loop.build import MODELS

    cmd = _build_cmd(ControllerCase("arcloop", "bent_tube_45", "cold", "modelm30"), tmp_path / "arcloop" / "c", 0,
                     100.0, 0.25)
    proc = Path(cmd[cmd.index("--model") + 1])
    base, wrong = yaml.safe_load(MODELS["cold"].read_text()), yaml.safe_load(proc.read_text())
    assert proc.name == "process_cold_wrong-30.yaml"
    assert wrong["a"] == pytest.approx(0.7 * base["a"]) and wrong["b"] == pytest.approx(0.7 * base["b"])


def test_a_case_summary_says_how_the_last_20_layers_sit_against_the_goal():
    from arcloop.experiments.controllers import ControllerCase

    t = [0.5] * 20 + [0.2] * 10 + [0.4] * 10 + [0.25] * 19 + [0.35]   # 60 layers
    s = ControllerCase("arcloop", "bent_tube_45", "cold", true_rmse_mm=t).summary()
    assert s["true_last20_median_mm"] == pytest.approx(0.25)           # 19 x 0.25, one 0.35
    assert s["true_share_over_goal_after_20"] == pytest.approx(11 / 40)  # 10 x 0.4 and the 0.35 of 40
    assert "true_last20_median_mm" not in ControllerCase("lab", "bent_tube_45", "cold", true_rmse_mm=t[:39]).summary()


def test_the_seeds_median_keeps_the_rms_figures_always_and_the_margins_where_a_seed_has_them():
    from arcloop.commands.experiment_controllers import _median_entry

    a = {"true_final_rmse_mm": 0.2, "true_max_rmse_mm": 0.5, "final_rmse_mm": 0.4, "max_rmse_mm": None,
         "true_last20_median_mm": 0.25, "standoff_events": 0, "completed_layers": 107, "planned_layers": 107}
    b = {**a, "true_final_rmse_mm": 0.3, "true_last20_median_mm": None, "standoff_events": 1,
         "completed_layers": 60}
    m = _median_entry([a, b])
    assert m["true_final_rmse_mm"] == pytest.approx(0.25) and m["max_rmse_mm"] is None
    assert m["true_last20_median_mm"] == pytest.approx(0.25) and "true_share_over_goal_after_20" not in m
    assert (m["standoff_events"], m["completed_layers"], m["seeds"]) == (1, 60, [a, b])


def test_short_in_process_experiment_writes_the_summary(tmp_path, capsys):
    from arcloop.cli import main

    code = main(["experiment", "controllers", "--in-process", "--out", str(tmp_path), "--layers", "8",
                 "--parts", "bent_tube_45_lab_seam", "--models", "cold"])
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) == {"lab", "arcloop"}
    for c in ("lab", "arcloop"):
        s = summary[c]["bent_tube_45_lab_seam:cold"]
        assert set(s) == {"true_final_rmse_mm", "true_max_rmse_mm", "final_rmse_mm", "max_rmse_mm",
                          "standoff_events", "completed_layers", "planned_layers"}
        assert s["completed_layers"] == s["planned_layers"] == 8
        assert 0 < s["true_final_rmse_mm"] <= s["true_max_rmse_mm"] < 3.0
    assert (tmp_path / "controllers.png").stat().st_size > 1000
    assert "arcloop" in capsys.readouterr().out
    assert main(["experiment", "controllers", "--in-process", "--out", str(tmp_path), "--parts", "cube"]) == 2
