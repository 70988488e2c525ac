"""INFORM parser, validator and writer: real jobs, the writer's layer job, corrupted jobs."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from _dx200_layer import circular_layer
from arcloop import core
from arcloop.config.process import load_process
from arcloop.dx200 import constants as dx
from arcloop.inform import (InformSyntaxError, JobWriteError, ValidationConfig, WriterConfig, check_file, check_text,
                            format_job, format_speed, job_name_problem, parse_job, sanitize_job_name, validate,
                            write_layer_job)
from arcloop.dx200.joint_limits import load_machine_limits
from arcloop.plan import planner
from arcloop.util.paths import REPO, URDF_DIR
from conftest import FIXTURES

FIX = FIXTURES / "inform"
REAL = sorted(FIX.glob("*.JBI"))
PKG = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def layer():
    return circular_layer()


@pytest.fixture(scope="module")
def layer_text(layer):
    w = write_layer_job(layer[0])
    return w.files[w.main + ".JBI"]


# ---- real jobs ---------------------------------------------------------------------------------------
def test_real_jobs_parse_and_validate():
    assert len(REAL) == 3
    for f in REAL:
        r = check_file(f)
        assert r.ok, r.messages()
        assert r.job is not None and r.job.name == f.stem


def test_real_job_contents_are_parsed_into_fields():
    j = parse_job((FIX / "R1-S1-NONCOORD.JBI").read_text())
    assert j.npos == (4, 0, 4, 0, 0, 0) and j.counts() == (4, 0, 4, 0, 0, 0)
    assert j.groups == [["RB1", "ST1"]] and j.tool == 0
    assert j.position("C00001").values == (-6744, -46438, -34826, -14046, -21223, 6588)
    assert j.position("EC00003").values == (-28898, 221232)
    last = j.instructions[-2].motion
    assert last.op == "MOVL" and last.targets == ["C00003", "EC00003"] and last.speed == 11.0
    s = parse_job((FIX / "R1-S1-SAMPLE.JBI").read_text())
    assert s.groups == [["RB1"], ["ST1"]]
    sm = s.instructions[4].motion
    assert sm.op == "SMOVL" and sm.plus.op == "MOVJ" and sm.plus.targets == ["EC00003"] and sm.plus.speed_tag is None
    assert [i.index for i in s.instructions] == list(range(7))
    assert s.instructions[0].file_line == 23 and s.instructions[1].file_line == 24
    a = parse_job((FIX / "AAA.JBI").read_text())
    assert a.instructions[1].motion.pl == 0 and a.tool == 12 and a.header_value("DATE") == "2023/09/07 14:54"


def test_real_jobs_round_trip_semantically():
    for f in REAL:
        j = parse_job(f.read_text())
        again = parse_job(format_job(j))
        assert format_job(again) == format_job(j)
        assert [p.values for p in again.positions] == [p.values for p in j.positions]
        assert [i.text for i in again.instructions] == [i.text for i in j.instructions]


def test_rectan_and_p_variables_and_comments_parse():
    text = "\r\n".join([
        "/JOB", "//NAME RECT1", "//POS", "///NPOS 1,0,0,2,0,0", "///USER 1", "///TOOL 1", "///POSTYPE USER",
        "///RECTAN", "///RCONF 0,0,0,0,0,0,0,0", "C00000=1205.010,-290.940,-448.110,-104.3500,35.0000,-180.0000",
        "///POSTYPE PULSE", "///PULSE", "P0001=0,-22155,-18106,0,-17887,0", "P0002=100,-22155,-18106,0,-17887,0",
        "//INST", "///DATE 2023/01/18 18:12", "///COMM rectangular test", "///ATTR SC,RW", "///GROUP1 RB1", "NOP",
        "'approach", "MOVL C00000 V=50.0 PL=3", "*LBL", "MOVJ P0001 VJ=10.00 NWAIT", "TIMER T=0.50",
        "MOVL P0002 V=12.5", "END", ""])
    j = parse_job(text)
    c = j.position("C00000")
    assert c.rectan and c.postype == "USER" and c.user == 1 and c.rconf == "0,0,0,0,0,0,0,0"
    assert c.values[0] == pytest.approx(1205.01)
    p = j.position("P001")
    assert p is not None and not p.rectan and p.values[1] == -22155
    assert j.instructions[1].op == "'" and j.instructions[3].op == "*"
    assert j.instructions[2].motion.pl == 3 and j.instructions[4].motion.tags == ["NWAIT"]
    r = check_text(text, "RECT1.JBI", file_name="RECT1.JBI")
    assert r.ok, r.messages()
    assert format_job(parse_job(format_job(j))) == format_job(j)


# ---- the writer --------------------------------------------------------------------------------------
def test_layer_job_validates_and_round_trips_unchanged(layer, layer_text):
    lj, _ = layer
    text = layer_text
    assert "\n" not in text.replace("\r\n", "")       # CRLF only
    job = parse_job(text)
    assert format_job(job) == text                     # round trip, byte for byte
    r = check_text(text, "LAYER_7_BENT_TUBE.JBI", ValidationConfig(v_min_mm_s=3, v_max_mm_s=17),
                   file_name="LAYER_7_BENT_TUBE.JBI")
    assert r.ok, r.messages()
    n = len(lj.speeds)
    assert job.name == "LAYER_7_BENT_TUBE"
    assert job.npos == (n + 3, 0, n + 3, 0, 0, 0) == job.counts()     # approach + N+1 points + retract
    assert job.tool == 0 and ("///POSTYPE PULSE", 6) in job.pos_header
    assert job.header_value("DATE") == "2026/12/13 21:05" and job.header_value("ATTR") == "SC,RW"
    assert job.groups == [["RB1"], ["ST1"]]
    ops = [i.op for i in job.instructions]
    # approach MOVJ, MOVL down at the approach speed, ARCON ... ARCOF, MOVL up to the retract pose
    assert ops[:4] == ["NOP", "'", "MOVJ", "MOVL"] and ops[4] == "ARCON" and ops[-3:] == ["ARCOF", "MOVL", "END"]
    assert job.instructions[4].condition == 216
    assert job.instructions[3].motion.speed == 20.0 and job.instructions[-2].motion.speed == 20.0
    movl = [i for i in job.instructions if i.op == "MOVL"][1:-1]
    assert len(movl) == n
    # pulses: independent conversion of the input joints, and speeds at 0.1 mm/s
    for k, inst in enumerate(movl):
        c = job.position(inst.motion.targets[0])
        ec = job.position(inst.motion.plus.targets[0])
        expect_c = [round(math.degrees(q) * ppd) for q, ppd in zip(lj.robot_q[k + 1], dx.PULSES_PER_DEG["MA2010"])]
        expect_ec = [round(math.degrees(q) * ppd) for q, ppd in zip(lj.station_q[k + 1], dx.PULSES_PER_DEG["D500B"])]
        assert list(c.values) == expect_c and list(ec.values) == expect_ec
        assert inst.motion.speed == pytest.approx(round(lj.speeds[k] * 10) / 10, abs=1e-9)
        assert inst.motion.speed >= 0.1


def test_group_modes(layer):
    lj, _ = layer
    # C00000 approach, C00001 first point: the first segment ends at C00002
    for mode, groups, first in (("coordinated", [["RB1", "ST1"]], "MOVL C00002 EC00002 V="),
                                ("smovl", [["RB1"], ["ST1"]], "SMOVL C00002 V="),
                                ("independent", [["RB1"], ["ST1"]], "MOVL C00002 V=")):
        w = write_layer_job(lj, WriterConfig(group_mode=mode, pl=0))
        text = w.files[w.main + ".JBI"]
        job = parse_job(text)
        assert job.groups == groups
        arcon = next(k for k, i in enumerate(job.instructions) if i.op == "ARCON")
        seg = job.instructions[arcon + 1]
        assert seg.text.startswith(first) and seg.motion.pl == 0
        assert format_job(job) == text and check_text(text).ok
    with pytest.raises(JobWriteError, match="group_mode"):
        write_layer_job(lj, WriterConfig(group_mode="sideways"))


def test_speed_resolution_and_never_zero():
    assert format_speed(9.25) == "9.3" and format_speed(9.24) == "9.2" and format_speed(0.06) == "0.1"
    assert format_speed(17.0) == "17.0" and format_speed(123.45) == "123.5"
    for bad in (0.0, 0.04, -3.0, float("nan")):
        with pytest.raises(JobWriteError):
            format_speed(bad)


def test_writer_rejects_bad_input(layer):
    lj, _ = layer
    import dataclasses
    with pytest.raises(JobWriteError, match="speeds"):
        write_layer_job(dataclasses.replace(lj, speeds=lj.speeds[:-1]))
    with pytest.raises(JobWriteError, match="station_q"):
        write_layer_job(dataclasses.replace(lj, station_q=lj.station_q[:, :1]))
    q = lj.robot_q.copy()
    q[10, 1] = 2.9       # MA2010 J2 upper limit 2.7053 rad
    with pytest.raises(JobWriteError, match="joint-limit"):
        write_layer_job(dataclasses.replace(lj, robot_q=q))
    with pytest.raises(JobWriteError, match="outside the configured"):
        write_layer_job(lj, WriterConfig(v_min_mm_s=3.0, v_max_mm_s=10.0))


def test_long_layer_is_split_under_a_parent(layer):
    lj, _ = layer
    w = write_layer_job(lj, WriterConfig(max_lines=40))
    parent = parse_job(w.files[w.main + ".JBI"])
    calls = [i.called_job for i in parent.instructions if i.op == "CALL"]
    assert len(calls) >= 3 and set(f"{c}.JBI" for c in calls) | {w.main + ".JBI"} == set(w.files)
    assert parent.npos == (0, 0, 0, 0, 0, 0)
    total_movl = 0
    for c in calls:
        text = w.files[c + ".JBI"]
        assert text.count("\r\n") <= 40
        r = check_text(text, c + ".JBI", file_name=c + ".JBI")
        assert r.ok, r.messages()
        total_movl += sum(1 for i in r.job.instructions if i.op == "MOVL")
    assert total_movl == len(lj.speeds) + 2          # + the MOVL down from the approach and up to the retract
    arc = [(c, i.op) for c in calls for i in parse_job(w.files[c + ".JBI"]).instructions if i.op in ("ARCON", "ARCOF")]
    assert arc == [(calls[0], "ARCON"), (calls[-1], "ARCOF")]
    # segment_lines point at the MOVL of each segment, in order
    assert len(w.segment_lines) == len(lj.speeds)
    for k, (name, line) in enumerate(w.segment_lines):
        inst = parse_job(w.files[name + ".JBI"]).instructions[line]
        assert inst.op == "MOVL"
    assert check_text(w.files[w.main + ".JBI"]).ok


def test_job_names():
    assert sanitize_job_name("layer 12/bent tube (45deg)") == "LAYER_12_BENT_TUBE_45DEG"
    assert len(sanitize_job_name("x" * 50)) == 32
    assert job_name_problem("A" * 32) is None
    assert "32" in job_name_problem("A" * 33)
    assert job_name_problem("BAD NAME") and job_name_problem("") and job_name_problem("A.B")
    with pytest.raises(JobWriteError):
        sanitize_job_name("///")


# ---- corrupted jobs: each defect reported at its line -------------------------------------------------
def _line_of(lines: list[str], prefix: str) -> int:
    return next(k for k, s in enumerate(lines) if s.startswith(prefix)) + 1


def _corrupt(text: str, fn) -> tuple[str, int]:
    lines = text.split("\r\n")[:-1]
    line = fn(lines)
    return "\r\n".join(lines) + "\r\n", line


def _set(lines, prefix, new):
    k = _line_of(lines, prefix)
    lines[k - 1] = new
    return k


CORRUPTIONS = {
    "npos": lambda L: _set(L, "///NPOS", "///NPOS 52,0,51,0,0,0"),
    "undefined-position": lambda L: _set(L, "MOVL C00010 ", L[_line_of(L, "MOVL C00010 ") - 1].replace("C00010", "C00099")),
    "unused-position": lambda L: (L.insert(_line_of(L, "EC00000="), "C00051=0,0,0,0,0,0"),
                                  L.__setitem__(_line_of(L, "///NPOS") - 1, "///NPOS 52,0,51,0,0,0"),
                                  _line_of(L, "C00051="))[-1],
    "speed": lambda L: _set(L, "MOVL C00020 ", "MOVL C00020 V=0.0 +MOVJ EC00020 VJ=10.00"),
    "joint-limit": lambda L: _set(L, "C00030=", "C00030=0,6000000,0,0,0,0"),
    "unknown-instruction": lambda L: _set(L, "MOVL C00005 ", "MOVX C00005 V=9.0"),
    "missing-end": lambda L: (L.pop(), len(L))[1],
    "syntax": lambda L: _set(L, "C00007=", "C00007=1,2,x,4,5,6"),
    "duplicate-position": lambda L: _set(L, "C00010=", L[_line_of(L, "C00008=") - 1]),  # the second C00008
    "after-end": lambda L: (L.append("MOVL C00003 V=5.0 +MOVJ EC00003 VJ=10.00"), len(L))[1],
    "nop": lambda L: _set(L, "NOP", "ARCOF"),
    "name": lambda L: _set(L, "//NAME", "//NAME " + "X" * 40),
}


@pytest.mark.parametrize("code", sorted(CORRUPTIONS))
def test_corrupted_job_is_rejected_at_the_right_line(layer_text, code):
    text, line = _corrupt(layer_text, CORRUPTIONS[code])
    r = check_text(text, "bad.JBI")
    assert not r.ok
    hits = [i for i in r.errors if i.code == code]
    assert hits, (code, r.messages())
    assert hits[0].line == line, (code, line, r.messages())


def test_speed_bounds_are_configurable(layer_text):
    r = check_text(layer_text, "x", ValidationConfig(v_min_mm_s=10.0, v_max_mm_s=11.0))
    bad = [i for i in r.errors if i.code == "speed"]
    assert bad and all("configured bounds" in i.message for i in bad)
    lines = layer_text.split("\r\n")
    for i in bad:
        v = float(lines[i.line - 1].split("V=")[1].split()[0])
        assert v < 10.0 or v > 11.0


def test_limits_come_from_the_urdf_when_present(tmp_path, layer_text):
    # a URDF with a narrow joint_1 (+-0.01 rad): the same job now violates it at every C position
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/><axis xyz="0 0 1"/>'
        f'<limit lower="{-0.01 if i == 1 else -3}" upper="{0.01 if i == 1 else 3}" velocity="2" effort="1"/></joint>'
        for i in range(1, 7))
    links = "".join(f'<link name="l{i}"/>' for i in range(7))
    (tmp_path / "ma2010.urdf").write_text(f'<robot name="ma2010">{links}{joints}</robot>')
    limits = load_machine_limits(tmp_path)
    assert limits["MA2010"].source.endswith("ma2010.urdf") and limits["MA2010"].upper_rad[0] == 0.01
    assert limits["D500B"].source == "table"
    r = check_text(layer_text, "x", ValidationConfig(limits=limits))
    jl = [i for i in r.errors if i.code == "joint-limit"]
    assert jl and all("axis 1" in i.message and "ma2010.urdf" in i.message for i in jl)
    assert check_text(layer_text, "x", ValidationConfig(limits=load_machine_limits(tmp_path / "none"))).ok


# ---- the CLI -----------------------------------------------------------------------------------------
def _cli(*args, cwd=None):
    env = {"PYTHONPATH": str(PKG), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "arcloop", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=60)


def test_cli_check_and_write(tmp_path, layer, layer_text):
    r = _cli("jbi", "check", *map(str, REAL))
    assert r.returncode == 0, r.stderr
    bad, line = _corrupt(layer_text, CORRUPTIONS["speed"])
    (tmp_path / "BAD.JBI").write_bytes(bad.encode())
    r = _cli("jbi", "check", "--json", str(REAL[0]), str(tmp_path / "BAD.JBI"))
    assert r.returncode == 1 and f"BAD.JBI:{line}: error: [speed]" in r.stderr
    summary = json.loads(r.stdout)
    assert summary[0]["valid"] and not summary[1]["valid"] and summary[0]["name"] == "AAA"
    lj, _ = layer
    data = {"name": "layer 7", "robot_q": lj.robot_q.tolist(), "station_q": lj.station_q.tolist(),
            "speeds": lj.speeds.tolist()}
    (tmp_path / "layer.json").write_text(json.dumps(data))
    r = _cli("jbi", "write", str(tmp_path / "layer.json"), "--out", str(tmp_path / "out"), "--date", "2026/12/13 21:05",
             "--v-min", "3", "--v-max", "17")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["main"] == "LAYER_7" and len(out["segment_lines"]) == 48
    text = Path(out["files"][0]).read_bytes().decode()
    job = parse_job(text)
    assert "ARCON ASF#(216)" in text and job.counts() == (49, 0, 49, 0, 0, 0)
    np.savez(tmp_path / "layer.npz", robot_q=lj.robot_q, station_q=lj.station_q, speeds=lj.speeds, weld_condition=205)
    r = _cli("jbi", "write", str(tmp_path / "layer.npz"), "--out", str(tmp_path / "out2"), "--group-mode", "smovl")
    assert r.returncode == 0, r.stderr
    assert "ARCON ASF#(205)" in Path(json.loads(r.stdout)["files"][0]).read_text()
    data["speeds"] = data["speeds"][:-1]
    (tmp_path / "short.json").write_text(json.dumps(data))
    r = _cli("jbi", "write", str(tmp_path / "short.json"), "--out", str(tmp_path / "out3"))
    assert r.returncode == 1 and "speeds" in r.stderr


def test_pulse_conversion_rounds_like_the_kinematics_model(layer):
    """The writer's conversion (dx200 constants) and the C++ kinematics' (the daemon's) give the same pulses."""
    model = core.CellModel.from_urdf_file(str(URDF_DIR / "cell.urdf"))
    lj, _ = layer
    assert np.array_equal(np.asarray(core.joints_to_pulses(model, "ma2010", lj.robot_q)),
                          dx.rad_to_pulses(lj.robot_q, "MA2010"))
    assert np.array_equal(np.asarray(core.joints_to_pulses(model, "d500b", lj.station_q)),
                          dx.rad_to_pulses(lj.station_q, "D500B"))


def test_cli_write_from_a_plan_file(tmp_path):
    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    plan.save(tmp_path / "plan.npz")
    r = _cli("jbi", "write", "--plan", str(tmp_path / "plan.npz"), "--layer-index", "5", "--out", str(tmp_path / "o"),
             "--v-min", "3", "--v-max", "17")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    job = parse_job(Path(out["files"][0]).read_text())
    pi, si = plan.traversal(5)
    assert plan.directions[5] == -1 and pi[0] == plan.n_segments      # layer 5 is driven backwards
    assert job.name == "BENT_TUBE_45_L005"
    approach, first = job.position("C00000"), job.position("C00001")    # C00000: the approach pose above C00001
    assert list(approach.values) == list(dx.rad_to_pulses(plan.q_approach[5], "MA2010"))
    assert list(first.values) == list(dx.rad_to_pulses(plan.q_robot[5][pi[0]], "MA2010"))
    speeds = [i.motion.speed for i in job.instructions if i.op == "MOVL"]
    assert speeds == [20.0] + [float(format_speed(v)) for v in plan.v_nom[5][si]] + [20.0]
    r = _cli("jbi", "write", "--plan", str(tmp_path / "plan.npz"), "--layer-index", "999", "--out", str(tmp_path / "o"))
    assert r.returncode == 1 and "layer" in r.stderr


def test_a_cells_own_urdf_file_gives_its_limits_to_the_uploads(tmp_path, layer_text):
    """The build and the clients validate against the cell config's URDF file (not the repository's folder):
    a cell URDF whose MA2010 axis 1 stops at 0.01 rad refuses the layer's job at upload, naming the file."""
    import re

    import yaml

    from arcloop.config.cell import load_cell_config
    from arcloop.dx200.client import Dx200Client, JobRejected
    from arcloop.loop.cells import with_cell_limits

    cell_urdf = tmp_path / "my_cell.urdf"
    text = (URDF_DIR / "cell.urdf").read_text()
    # the first MA2010 joint's upper limit, narrowed
    m = re.search(r'<joint name="ma2010[^"]*"[^>]*type="revolute".*?upper="([^"]+)"', text, re.S)
    assert m is not None
    cell_urdf.write_text(text[:m.start(1)] + "0.01" + text[m.end(1):])
    limits = load_machine_limits(cell_urdf)
    assert limits["MA2010"].source == str(cell_urdf) and limits["MA2010"].upper_rad[0] == 0.01
    assert limits["MA1440"].source == str(cell_urdf)          # the file alone: no table, no other URDF
    cfg_file = tmp_path / "cell.yaml"
    cfg_file.write_text(yaml.safe_dump({"cell": "t", "urdf": str(cell_urdf)}))
    client = Dx200Client(ftp_port=1)           # never connects: the validation refuses before any FTP
    given = with_cell_limits(client, load_cell_config(cfg_file))   # the build's writer gets the same limits
    assert given is client.validation.limits and given["MA2010"].upper_rad[0] == 0.01
    with pytest.raises(JobRejected, match="joint-limit.*my_cell.urdf"):
        client.upload_jobs({"L1.JBI": layer_text})


def test_pulse_position_lines_parse_the_same_on_the_fast_path(layer_text):
    """A pulse position line as the writer puts it (integers, commas, no spaces) is read in one match; the
    values, their texts and the errors are those of the general path (spaces, signs, decimals, junk)."""
    from arcloop.inform.parser import InformSyntaxError, parse_job

    lines = layer_text.split("\r\n")
    at = _line_of(lines, "C00007=") - 1
    variants = {"C00007=1,-2,+3,0,-0,600000": (1, -2, 3, 0, 0, 600000),
                "C00007=1, -2 ,+3,0,-0,600000": (1, -2, 3, 0, 0, 600000)}
    for line, want in variants.items():
        lines[at] = line
        job = parse_job("\r\n".join(lines), "x.JBI")
        p = next(p for p in job.positions if p.kind == "C" and p.index == 7)
        assert p.values == want and all(type(v) is int for v in p.values)
        assert p.value_texts == tuple(t.strip() for t in line.split("=", 1)[1].split(","))
    for bad, why in (("C00007=1,2,3.5,4,5,6", "pulse values must be integers"), ("C00007=1,2,,4,5,6", "numbers"),
                     ("C00007=1,2,3,4,5,6,", "numbers"), ("C00007=1,2,0x3,4,5,6", "numbers")):
        lines[at] = bad
        with pytest.raises(InformSyntaxError, match=why) as e:
            parse_job("\r\n".join(lines), "x.JBI")
        assert e.value.line == at + 1
