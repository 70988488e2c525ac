"""The control law (arcloop.loop.control_law) and the loop settings' precedence (arcloop.loop.settings)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from arcloop.config import schema
from arcloop.config.process import ProcessConfig
from arcloop.config.schema import ConfigError
from arcloop.loop.control_law import certified_speeds, corrected_targets, speed_request
from arcloop.loop.settings import DEFAULT_BETA, LoopSettings


def test_corrected_targets_subtract_the_measured_error_and_weigh_out_the_missing():
    dh_nom = np.array([1.5, 1.6, 1.7, 1.8])
    e = np.array([0.2, np.nan, -0.1, 0.0])
    t = corrected_targets(dh_nom, e)
    np.testing.assert_allclose(t.dh_target_mm, [1.3, 1.6, 1.8, 1.8])   # dh_d = dh_nom - e; missing: nominal
    np.testing.assert_array_equal(t.weights, [1.0, 0.0, 1.0, 1.0])
    assert t.measured_segments == 3
    first = corrected_targets(dh_nom, None)   # no previous layer: nominal, nothing measured
    np.testing.assert_array_equal(first.dh_target_mm, dh_nom)
    assert first.measured_segments == 0 and not first.weights.any()
    with pytest.raises(ValueError, match="expected 4 errors"):
        corrected_targets(dh_nom, np.zeros(3))


def test_speed_request_clips_the_initial_guess_to_the_bounds():
    t = corrected_targets(np.full(3, 1.6), np.zeros(3))
    req = speed_request(t, np.array([2.0, 8.0, 20.0]), -0.37, 1.215, 3.0, 17.0, 0.11)
    assert req["v0"] == [3.0, 8.0, 17.0]
    assert (req["a"], req["b"], req["v_min"], req["v_max"], req["beta"]) == (-0.37, 1.215, 3.0, 17.0, 0.11)
    assert req["dh_target"] == pytest.approx([1.6] * 3) and req["weights"] == [1.0] * 3


@pytest.mark.parametrize("answer", [
    {"v": [8.0, 8.0, 8.0], "converged": False},            # not certified by the solver
    {"v": [8.0, 8.0], "converged": True},                  # wrong size
    {"v": [8.0, 17.5, 8.0], "converged": True},            # above v_max
    {"v": [8.0, math.nan, 8.0], "converged": True},        # not finite
    {"converged": True},                                   # no speeds at all
])
def test_an_uncertified_profile_is_refused(answer):
    assert certified_speeds(answer, 3, 3.0, 17.0) is None


def test_a_certified_profile_is_taken():
    v = certified_speeds({"v": [3.0, 9.5, 17.0], "converged": True}, 3, 3.0, 17.0)
    np.testing.assert_array_equal(v, [3.0, 9.5, 17.0])


def _process(**kw) -> ProcessConfig:
    return ProcessConfig(**{"name": "p", "a": -0.4, "b": 1.6, "v_min_mm_s": 4.0, "v_max_mm_s": 15.0, **kw})


def test_settings_precedence_default_then_process_then_command_line():
    s = LoopSettings.resolve(_process())
    assert (s.a, s.b, s.v_min_mm_s, s.v_max_mm_s, s.beta) == (-0.4, 1.6, 4.0, 15.0, DEFAULT_BETA)
    s = LoopSettings.resolve(_process(beta=0.5))
    assert s.beta == 0.5
    s = LoopSettings.resolve(_process(beta=0.5), {"beta": 0.2, "v_min_mm_s": 5.0, "v_max_mm_s": None, "mode": "open"})
    assert (s.beta, s.v_min_mm_s, s.v_max_mm_s, s.mode) == (0.2, 5.0, 15.0, "open")
    assert schema.from_mapping(LoopSettings, schema.to_dict(s)) == s   # as the build store keeps them


@pytest.mark.parametrize("override, key", [
    ({"beta": math.nan}, "beta"), ({"v_min_mm_s": 17.0, "v_max_mm_s": 3.0}, "v_max_mm_s"),
    ({"beta": -1.0}, "beta"), ({"mode": "sideways"}, "mode"), ({"missing_fraction_max": 2.0}, "missing_fraction_max"),
])
def test_bad_settings_are_refused_naming_the_setting(override, key):
    with pytest.raises(ConfigError, match=key):
        LoopSettings.resolve(_process(), override, "arcloop build options")
