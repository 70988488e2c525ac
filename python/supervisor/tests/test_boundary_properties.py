"""Property-based tests (hypothesis) of what crosses a boundary (docs/reliability.md): the supervisor's
heights check, the camera frame message and the DX200 state packet. For any input the receiver either
accepts it or says why in one message: it never raises anything else, and what a writer writes reads
back the same."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arcloop import core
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


@FAST
@given(st.integers(1, 40), st.integers(1, 40), st.sampled_from([np.uint16, np.uint8]), st.integers(-2**62, 2**62),
       st.integers(0, 2**63), st.integers(-1, 9999), st.integers(-1, 10**6), st.integers(0, 3), st.data())
def test_frame_message_round_trip(w, h, dtype, t_ns, index, line, layer, flags, data):
    info = np.iinfo(dtype)
    pix = np.asarray(data.draw(st.lists(st.integers(int(info.min), int(info.max)), min_size=w * h, max_size=w * h)),
                     dtype).reshape(h, w)
    msg = core.encode_frame_message(pix, t_ns, index, job_line=line, layer=layer, flags=flags)
    hdr, back = core.decode_frame_message(msg)
    assert (hdr.width, hdr.height, hdr.timestamp_ns, hdr.frame_index, hdr.job_line, hdr.layer, hdr.flags) == \
        (w, h, t_ns, index, line, layer, flags)
    np.testing.assert_array_equal(back, pix)


@FAST
@given(st.binary(max_size=200))
def test_any_bytes_are_a_frame_or_a_frame_message_error(blob):
    try:
        hdr, pix = core.decode_frame_message(blob)
    except ValueError as e:
        assert str(e).startswith("frame message:")
        return
    assert pix.shape == (hdr.height, hdr.width) and len(blob) >= core.FRAME_HEADER_SIZE


@FAST
@given(st.binary(max_size=300))
def test_any_bytes_are_a_state_packet_or_a_value_error(blob):
    try:
        s = core.decode_dx200_state(blob)
    except ValueError:
        assert len(blob) != core.DX200_STATE_BYTES
        return
    assert len(blob) == core.DX200_STATE_BYTES
    assert core.encode_dx200_state(s) == blob or core.decode_dx200_state(core.encode_dx200_state(s)).clock == s.clock


@FAST
@given(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**31 - 1), st.integers(0, 2**31 - 1),
       st.lists(st.integers(-2**31, 2**31 - 1), min_size=6, max_size=6))
def test_state_packet_round_trip(clock, line, flags, pulses):
    s = core.Dx200State()
    s.clock, s.job_line, s.flags = clock, line, flags
    s.robot1_pulses = np.asarray(pulses, np.int32)
    back = core.decode_dx200_state(core.encode_dx200_state(s))
    assert (back.clock, back.job_line, back.flags) == (clock, line, flags)
    np.testing.assert_array_equal(back.robot1_pulses, pulses)


def test_the_height_limit_is_exact_at_its_edge():
    """The largest height is accepted, the next float is not; a missing job name is not checked."""
    assert check_heights({"layer": 1, "height_mm": [MAX_ABS_HEIGHT_MM]}, 1, None, 1) is None
    over = float(np.nextafter(MAX_ABS_HEIGHT_MM, math.inf))
    assert check_heights({"layer": 1, "height_mm": [over]}, 1, None, 1).startswith("'height_mm'[0] is ")
    assert check_heights({"layer": 1, "height_mm": [1.0]}, 1, None, 2) == \
        "'height_mm' has 1 values, expected 2 (the layer's segments)"
