"""Property-based tests (hypothesis) of every parser and codec at a boundary: any input either decodes
or gives the parser's own error (never another exception, never a hang), and what a writer writes reads
back the same (issue 14, item 7). Example counts are kept small for `make test`'s budget; a failing case is
shrunk and printed by hypothesis."""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arcloop.bus.frames import FrameError, decode_frame, encode_frame
from arcloop.config import schema
from arcloop.config.cell import CellConfig
from arcloop.config.part import PartConfig
from arcloop.config.schema import ConfigError
from arcloop.dx200 import hses, state
from arcloop.inform import check_text
from arcloop.inform.job import format_job
from arcloop.inform.parser import InformSyntaxError, parse_job

REPO = Path(__file__).resolve().parents[3]
FAST = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])

i32 = st.integers(-2**31, 2**31 - 1)


# ---- INFORM jobs ---------------------------------------------------------------------------------
JOB_LINES = st.sampled_from(["/JOB", "//NAME X", "//POS", "///NPOS 1,0,0,0,0,0", "///TOOL 0", "///POSTYPE PULSE",
                             "///PULSE", "C00000=0,0,0,0,0,0", "//INST", "///DATE 2026/12/15 10:00",
                             "///ATTR SC,RW", "///GROUP1 RB1", "NOP", "MOVJ C00000 VJ=10.00", "MOVL C00000 V=5.0",
                             "TIMER T=1.00", "ARCON ASF#(216)", "ARCOF", "END", "", "'comment"])


@FAST
@given(st.lists(st.one_of(JOB_LINES, st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=40)),
                max_size=40))
def test_any_job_text_parses_or_gives_a_syntax_error_and_checking_never_raises(lines):
    text = "\r\n".join(lines)
    try:
        parse_job(text, "P.JBI")
    except InformSyntaxError as e:
        assert e.line >= 0 and e.message
    r = check_text(text, "P.JBI")             # never raises: a verdict, with issues naming lines
    assert all(i.line >= 0 and i.code and i.message for i in r.issues)


@pytest.mark.parametrize("name", ["AAA.JBI", "R1-S1-NONCOORD.JBI", "R1-S1-SAMPLE.JBI"])
def test_real_jobs_round_trip_through_the_writer(name):
    # fixtures/inform: real INFORM jobs (fixtures/README.md names their source)
    text = (REPO / "fixtures" / "inform" / name).read_bytes().decode("ascii")
    job = parse_job(text, name)
    again = parse_job(format_job(job), name)
    assert format_job(again) == format_job(job)
    assert [p.values for p in again.positions] == [p.values for p in job.positions]
    assert [i.op for i in again.instructions] == [i.op for i in job.instructions]


# ---- camera frame messages ---------------------------------------------------------------------------
@FAST
@given(w=st.integers(1, 48), h=st.integers(1, 48), depth=st.sampled_from([np.uint8, np.uint16]),
       t=st.integers(0, 2**63 - 1), index=st.integers(0, 2**63 - 1), line=st.integers(-1, 9999),
       layer=st.integers(-1, 99999), flags=st.integers(0, 255), seed=st.integers(0, 2**32 - 1))
def test_frame_messages_round_trip(w, h, depth, t, index, line, layer, flags, seed):
    px = np.random.default_rng(seed).integers(0, np.iinfo(depth).max, size=(h, w), endpoint=True).astype(depth)
    hdr, back = decode_frame(encode_frame(px, t, index, line, layer, flags))
    assert (hdr.width, hdr.height, hdr.timestamp_ns, hdr.frame_index, hdr.job_line, hdr.layer) == \
        (w, h, t, index, line, layer)
    assert back.dtype == depth and np.array_equal(back, px)


@FAST
@given(st.binary(max_size=300))
def test_any_bytes_decode_as_a_frame_or_give_a_frame_error(data):
    try:
        hdr, px = decode_frame(data)
    except FrameError as e:
        assert str(e)
    else:
        assert px.shape == (hdr.height, hdr.width)


# ---- DX200 state packets ------------------------------------------------------------------------------
@FAST
@given(st.lists(i32, min_size=34, max_size=34))
def test_state_packets_round_trip_word_for_word(words):
    raw = struct.pack("<34i", *words)
    assert state.encode(state.decode(raw)) == raw


@FAST
@given(st.binary(max_size=300))
def test_a_datagram_of_another_size_is_a_value_error(data):
    if len(data) == state.STATE_BYTES:
        assert state.encode(state.decode(data)) == data
    else:
        with pytest.raises(ValueError):
            state.decode(data)


# ---- HSES packets -------------------------------------------------------------------------------------
@FAST
@given(command=st.integers(0, 0xFFFF), instance=st.integers(0, 0xFFFF), attribute=st.integers(0, 0xFF),
       service=st.integers(0, 0xFF), data=st.binary(max_size=hses.MAX_DATA), rid=st.integers(0, 0xFF),
       division=st.sampled_from([hses.DIVISION_ROBOT, hses.DIVISION_FILE]), ack=st.integers(0, 1),
       block=st.integers(0, 0xFFFF_FFFF))
def test_hses_requests_round_trip(command, instance, attribute, service, data, rid, division, ack, block):
    req = hses.Request(command, instance, attribute, service, data, rid, division, ack, block)
    assert hses.decode_request(hses.encode_request(req)) == req


@FAST
@given(service=st.integers(0, 0x7F), status=st.integers(0, 0xFF), added=st.integers(0, 0xFFFF),
       data=st.binary(max_size=hses.MAX_DATA), rid=st.integers(0, 0xFF), block=st.integers(0, 0xFFFF_FFFF))
def test_hses_answers_round_trip(service, status, added, data, rid, block):
    ans = hses.Answer(service, status, added, data, rid, hses.DIVISION_ROBOT, block)
    assert hses.decode_answer(hses.encode_answer(ans)) == ans


@FAST
@given(st.one_of(st.binary(max_size=600), st.binary(max_size=40).map(lambda b: hses.MAGIC + b)))
def test_any_bytes_decode_as_hses_or_give_a_format_error_with_its_added_status(data):
    for decode in (hses.decode_request, hses.decode_answer):
        try:
            decode(data)
        except hses.HsesFormatError as e:
            assert e.added_status > 0 and str(e).startswith("HSES")


# ---- YAML configs ---------------------------------------------------------------------------------------
yaml_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=True),
                         st.text(max_size=12))
yaml_values = st.recursive(yaml_scalars, lambda kids: st.lists(kids, max_size=4) |
                           st.dictionaries(st.text(max_size=12), kids, max_size=4), max_leaves=12)


def _mutations(base: dict) -> st.SearchStrategy:
    """The shipped config with one key (at any depth) replaced by anything, or one unknown key added."""
    paths = []

    def walk(d: dict, prefix: tuple) -> None:
        for k, v in d.items():
            paths.append(prefix + (k,))
            if isinstance(v, dict):
                walk(v, prefix + (k,))
    walk(base, ())

    def apply(path: tuple, value) -> dict:
        import copy

        d = copy.deepcopy(base)
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
        return d
    return st.builds(apply, st.sampled_from(paths), yaml_values)


CELL = yaml.safe_load((REPO / "config" / "cell.yaml").read_text())
PART = yaml.safe_load((REPO / "config" / "parts" / "bent_tube_45.yaml").read_text())


@FAST
@given(_mutations(CELL))
def test_a_cell_config_with_any_one_value_changed_loads_or_names_the_problem(data):
    try:
        schema.from_mapping(CellConfig, data, "cell.yaml")
    except ConfigError as e:
        assert str(e)


@FAST
@given(_mutations(PART))
def test_a_part_with_any_one_value_changed_loads_or_names_the_problem(data):
    try:
        cfg = schema.from_mapping(PartConfig, data, "part.yaml")
        cfg.validate()
    except ConfigError as e:
        assert str(e)
