"""Property-based tests (hypothesis) of the supervisor's heights check (docs/reliability.md): for any
input it accepts the message or says why in one line, never raises; every well-formed message of the
layer is accepted and every broken one refused. (The frame message, state packet and other codecs:
tests/test_properties.py on main.)"""
from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arcloop.loop.heights_check import MAX_ABS_HEIGHT_MM, check_heights

FAST = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_json = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
                     lambda c: st.lists(c, max_size=6) | st.dictionaries(st.text(max_size=10), c, max_size=6),
                     max_leaves=30)
_height = st.none() | st.floats(min_value=-MAX_ABS_HEIGHT_MM, max_value=MAX_ABS_HEIGHT_MM, allow_nan=False)


@st.composite
def _good_heights(draw):
    n = draw(st.integers(1, 60))
    layer = draw(st.integers(0, 500))
    job = f"P_L{layer:03d}"
    msg = {"layer": layer, "job": job, "segments": n, "height_mm": draw(st.lists(_height, min_size=n, max_size=n)),
           "count": draw(st.lists(st.integers(0, 10**6), min_size=n, max_size=n)),
           "spread_mm": draw(st.lists(_height, min_size=n, max_size=n))}
    return msg, layer, job, n


@FAST
@given(_good_heights())
def test_every_well_formed_heights_message_of_the_layer_is_accepted(case):
    msg, layer, job, n = case
    assert check_heights(msg, layer, job, n) is None
    assert check_heights(msg, layer, job.lower(), n) is None   # job names compare as the controller does


@FAST
@given(_good_heights(), st.sampled_from(["short", "long", "nan", "inf", "text", "bool", "layer", "job", "huge"]))
def test_every_broken_heights_message_is_refused_with_a_reason(case, how):
    msg, layer, job, n = case
    h = list(msg["height_mm"])
    if how == "short":
        h = h[:-1]
    elif how == "long":
        h = h + [1.0]
    elif how in ("nan", "inf", "text", "bool", "huge"):
        h[len(h) // 2] = {"nan": math.nan, "inf": math.inf, "text": "1.0", "bool": True,
                          "huge": 10 * MAX_ABS_HEIGHT_MM}[how]
    bad = {**msg, "height_mm": h}
    if how == "layer":
        bad["layer"] = layer + 1
    if how == "job":
        bad["job"] = job + "X"
    reason = check_heights(bad, layer, job, n)
    assert isinstance(reason, str) and reason


@FAST
@given(_json, st.integers(0, 10), st.integers(1, 10))
def test_any_json_value_is_accepted_or_refused_never_raises(value, layer, n):
    reason = check_heights(value, layer, "P_L001", n)
    assert reason is None or isinstance(reason, str)
    if reason is None:   # then it really is the layer's
        assert value["layer"] == layer and len(value["height_mm"]) == n


def test_the_height_limit_is_exact_at_its_edge():
    """The largest height is accepted, the next float is not; a missing job name is not checked."""
    assert check_heights({"layer": 1, "height_mm": [MAX_ABS_HEIGHT_MM]}, 1, None, 1) is None
    over = float(np.nextafter(MAX_ABS_HEIGHT_MM, math.inf))
    assert check_heights({"layer": 1, "height_mm": [over]}, 1, None, 1).startswith("'height_mm'[0] is ")
    assert check_heights({"layer": 1, "height_mm": [1.0]}, 1, None, 2) == \
        "'height_mm' has 1 values, expected 2 (the layer's segments)"
