"""The DX200 emulator: real jobs execute, a written layer job runs with the right timing over the real
protocols (ftplib, port-80 commands, UDP), malformed input never crashes or hangs it.
Only 127.0.0.1, ports chosen at run time; every process and thread is stopped."""
from __future__ import annotations

import ftplib
import io
import json
import math
import os
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from _dx200_layer import RADIUS_MM, cell_model, circular_layer, state_packets, torch_pose
from arcloop.config.process import load_process
from arcloop.dx200 import constants as dx
from arcloop.dx200 import state as dx_state
from arcloop.dx200.client import Dx200Client, StateReceiver
from arcloop.dx200.joint_limits import load_machine_limits
from arcloop.inform import WriterConfig, layer_job_from_plan, parse_job, write_layer_job
from arcloop.plan import planner
from arcloop.twin.dx200.emulator import Dx200Emulator
from arcloop.twin.dx200.kinematics import CellKinematics
from arcloop.util.paths import REPO
from conftest import FIXTURES

pytestmark = pytest.mark.filterwarnings("ignore:The (asyncore|asynchat) module is deprecated:DeprecationWarning")
FIX = FIXTURES / "inform"
PKG = Path(__file__).resolve().parents[1]


def _client(e: Dx200Emulator) -> Dx200Client:
    return Dx200Client("127.0.0.1", e.ports["command_port"], e.ports["ftp_port"], timeout_s=3.0)


def _run(c: Dx200Client, job: str, timeout_s: float = 30.0) -> None:
    c.start(job)
    c.wait_until(lambda s: not s.running, timeout_s=timeout_s, period_s=0.02)


def _upload_and_run(emu: Dx200Emulator, written) -> list:
    """Uploads a written job's files, runs its main job to the end: the segment events."""
    segs: list = []
    emu.on_segment(segs.append)
    c = _client(emu)
    for f, text in written.files.items():
        c.upload_job(f, text)
    with c:
        c.svon(True)
        _run(c, written.main, timeout_s=60)
    return segs


def test_real_jobs_execute_in_order_and_end_at_their_last_position(tmp_path):
    limits = load_machine_limits()
    with Dx200Emulator(time_scale=400.0, jobs_dir=tmp_path / "JOB") as emu:
        events = []
        emu.on_segment(lambda ev: events.append(ev))
        c = _client(emu)
        for f in sorted(FIX.glob("*.JBI")):
            c.upload_job(f)
        with c:
            c.svon(True)
            for f in sorted(FIX.glob("*.JBI")):
                job = parse_job(f.read_text())
                events.clear()
                _run(c, job.name, timeout_s=30)
                ends = [(ev.job, ev.line) for ev in events if ev.kind == "end"]
                motions = [(job.name, i.index) for i in job.motions()]
                assert ends == motions, f.name
                last = job.motions()[-1].motion
                targets = last.targets + (last.plus.targets if last.plus else [])
                c_pos = next(t for t in targets if t.startswith("C"))
                expect = list(job.position(c_pos).values)
                ec_pos = next((t for t in targets if t.startswith("EC")), None)
                got = c.rposj()
                assert got[:6] == expect, f.name
                if ec_pos:
                    assert got[6:] == list(job.position(ec_pos).values)
                # the first MOVJ's duration: slowest joint at VJ % of its velocity limit
                first = next(ev for ev in events if ev.kind == "start")
                inst = job.motions()[0].motion
                vj = inst.speed / 100.0
                t_r = np.max(np.abs(first.robot_q1 - first.robot_q0) / (np.array(limits["MA2010"].velocity_rad_s) * vj))
                st_vj = (inst.plus.speed if inst.plus else inst.speed) / 100.0
                t_s = np.max(np.abs(first.station_q1 - first.station_q0) / (np.array(limits["D500B"].velocity_rad_s) * st_vj))
                assert first.duration_s == pytest.approx(max(t_r, t_s), rel=1e-12)


@pytest.fixture(scope="module")
def layer():
    lj, pts = circular_layer(speeds=7.0 + 2.0 * np.sin(2 * np.pi * np.arange(48) / 48))
    return lj, pts


def _read_json_line(proc: subprocess.Popen, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    buf = b""
    while time.monotonic() < deadline:
        r, _, _ = select.select([proc.stdout], [], [], 0.1)
        if r:
            ch = os.read(proc.stdout.fileno(), 4096)
            if not ch:
                break
            buf += ch
            if b"\n" in buf:
                return json.loads(buf.split(b"\n")[0])
        if proc.poll() is not None:
            break
    raise AssertionError(f"emulator did not report ready: {buf!r} {proc.stderr.read() if proc.poll() is not None else ''}")


def test_integration_ftp_upload_command_start_udp_timing(tmp_path, layer):
    lj, pts = layer
    written = write_layer_job(lj, WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0))
    fname = written.main + ".JBI"
    rx = StateReceiver("127.0.0.1", 0)
    env = {**os.environ, "PYTHONPATH": str(PKG)}
    proc = subprocess.Popen([sys.executable, "-m", "arcloop", "--log-level", "warning", "twin", "dx200",
                             "--host", "127.0.0.1", "--ftp-port", "0", "--command-port", "0",
                             "--state-to", f"127.0.0.1:{rx.port}", "--time-scale", "8",
                             "--jobs-dir", str(tmp_path / "JOB")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    packets: list[tuple[int, int, int]] = []
    stop = threading.Event()

    def receive():
        while not stop.is_set():
            s = rx.recv(0.1)
            if s is not None:
                packets.append((s.clock, s.job_line, s.flags))
    t = threading.Thread(target=receive, daemon=True)
    try:
        info = _read_json_line(proc, 20)
        assert info["ready"] and info["ftp_port"] > 0 and info["command_port"] > 0
        assert info["state_to"] == f"127.0.0.1:{rx.port}"
        # upload with plain ftplib, as any FTP client would
        ftp = ftplib.FTP()
        ftp.connect("127.0.0.1", info["ftp_port"], timeout=5)
        ftp.login("ftp", "")
        ftp.cwd("JOB")
        reply = ftp.storbinary(f"STOR {fname}", io.BytesIO(written.files[fname].encode()))
        assert reply.startswith("226")
        assert ftp.nlst() == [fname]
        ftp.quit()
        t.start()
        with Dx200Client("127.0.0.1", info["command_port"], timeout_s=5) as c:
            c.svon(True)
            c.start(written.main)
            c.wait_until(lambda s: s.running, timeout_s=5, period_s=0.01)
            c.wait_until(lambda s: not s.running, timeout_s=60, period_s=0.05)
        time.sleep(0.1)
    finally:
        stop.set()
        if t.is_alive():
            t.join(5)
        rx.close()
        proc.terminate()
        try:
            rc = proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait(5)
    assert rc == 0, proc.stderr.read()
    clocks = np.array([p[0] for p in packets])
    lines = np.array([p[1] for p in packets])
    assert len(packets) > 1000
    assert np.all(np.diff(clocks) == 4), "one packet per 4 ms of controller time, none lost"
    running = np.array([bool(p[2] & dx_state.FLAG_RUNNING) for p in packets])
    assert all(p[2] & dx_state.FLAG_SERVO_ON for p in packets[-10:])
    run_lines = lines[running]
    assert np.all(np.diff(run_lines) >= 0), "job lines advance in order"
    seg_lines = [line for _, line in written.segment_lines]
    assert set(seg_lines) <= set(run_lines.tolist())
    # segment durations from the stream vs chord / V (the chord in closed form: the circle's)
    chord = 2 * RADIUS_MM * math.sin(math.pi / 48)
    assert np.allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), chord, rtol=1e-9)
    job = parse_job(written.files[fname])
    first_t = {}
    for clk, ln, run in zip(clocks, lines, running):
        if run and ln not in first_t:
            first_t[int(ln)] = int(clk)
    errors = []
    for k, line in enumerate(seg_lines):
        t0 = first_t[line]
        t1 = min(v for ln, v in first_t.items() if ln > line)
        v = job.instructions[line].motion.speed
        expect_ms = chord / v * 1000.0
        errors.append(abs((t1 - t0) - expect_ms) / expect_ms)
    print(f"segment duration error vs chord/V: max {max(errors):.4f}, mean {np.mean(errors):.4f}")
    assert max(errors) < 0.02, max(errors)
    assert np.mean(errors) < 0.01


def _raw(emu: Dx200Emulator) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", emu.ports["command_port"]), timeout=5)
    return s


def _read_all(s: socket.socket, timeout: float = 5.0) -> bytes:
    s.settimeout(timeout)
    out = b""
    while True:
        try:
            ch = s.recv(4096)
        except socket.timeout:
            raise AssertionError(f"server neither replied nor closed: {out!r}")
        except ConnectionResetError:
            return out
        if not ch:
            return out
        out += ch


@pytest.fixture
def emu(tmp_path):
    e = Dx200Emulator(time_scale=20.0, jobs_dir=tmp_path / "JOB", command_timeout_s=1.0, payload_timeout_s=0.5)
    e.start()
    yield e
    e.stop()


CONNECT = dx.CONNECT_LINE.encode()


@pytest.mark.parametrize("data, expect", [
    (b"\x00\xff\x13garbage\r\n", b"NG: "),                                         # not ASCII
    (b"GET / HTTP/1.1\r\n\r\n", b"NG: expected 'CONNECT"),                          # another protocol
    (CONNECT + b"HOSTCTRL_REQUEST SVON\r\n", b"NG: expected 'HOSTCTRL_REQUEST"),    # missing length
    (CONNECT + b"HOSTCTRL_REQUEST SVON -1\r\n", b"NG: payload length"),
    (CONNECT + b"HOSTCTRL_REQUEST START 99999999\r\n", b"NG: payload of 99999999 bytes is larger"),  # oversized
    (CONNECT + b"HOSTCTRL_REQUEST SVON 2\r\n1", b"NG: truncated payload"),          # truncated payload
    (CONNECT + b"HOSTCTRL_REQ", b"NG: truncated request"),                           # truncated line
    (CONNECT + b"A" * 5000, b"NG: request line longer"),                            # oversized line
    (CONNECT + b"HOSTCTRL_REQUEST RSTATS 0\r\nrandom words here\r\n", b"NG: expected 'HOSTCTRL_REQUEST"),
])
def test_malformed_input_gets_an_error_and_a_closed_connection(emu, data, expect):
    s = _raw(emu)
    try:
        s.sendall(data)
        out = _read_all(s)
    finally:
        s.close()
    assert expect in out, out
    # the server is alive and answers a proper client afterwards
    with _client(emu) as c:
        assert "AUTO" in c.rstats().flags


def test_second_client_is_refused_and_the_first_keeps_working(emu):
    with _client(emu) as c:
        c.svon(True)
        s = _raw(emu)
        try:
            s.sendall(CONNECT)
            out = _read_all(s)
        finally:
            s.close()
        assert out.startswith(b"NG: busy")
        assert c.rstats().servo_on
    with _client(emu) as c2:                                   # free again once the first left
        assert c2.rstats().servo_on


def test_many_bad_clients_do_not_leak_threads(emu):
    before = threading.active_count()
    for _ in range(20):
        s = _raw(emu)
        s.sendall(b"\r\n")
        _read_all(s)
        s.close()
    time.sleep(0.2)
    assert threading.active_count() <= before + 1
    with _client(emu) as c:
        assert c.rstats()


def test_ftp_refuses_bad_uploads_like_a_controller(emu):
    ftp = ftplib.FTP()
    ftp.connect("127.0.0.1", emu.ports["ftp_port"], timeout=5)
    ftp.login("ftp", "")
    try:
        ftp.cwd("JOB")
        with pytest.raises(ftplib.error_perm, match="550 JOB REJECTED.*:1: .*JOB"):
            ftp.storbinary("STOR JUNK.JBI", io.BytesIO(b"this is not a job\r\n"))
        with pytest.raises(ftplib.error_perm, match="550 JOB REJECTED.*NUL"):
            ftp.storbinary("STOR BIN.JBI", io.BytesIO(b"/JOB\r\n\x00\x01\x02"))
        with pytest.raises(ftplib.error_perm, match="550"):
            ftp.storbinary("STOR notes.txt", io.BytesIO(b"hello"))
        with pytest.raises(ftplib.error_perm, match="550"):
            ftp.storbinary("STOR ../x.JBI", io.BytesIO((FIX / "AAA.JBI").read_bytes()))
        text = (FIX / "AAA.JBI").read_text().replace("END\n", "")
        with pytest.raises(ftplib.error_perm, match="missing-end"):
            ftp.storbinary("STOR AAA.JBI", io.BytesIO(text.encode()))
        assert ftp.nlst() == []
        ftp.storbinary("STOR AAA.JBI", io.BytesIO((FIX / "AAA.JBI").read_bytes()))
        assert ftp.nlst() == ["AAA.JBI"]
        with pytest.raises(ftplib.error_perm, match="500"):
            ftp.sendcmd("XYZZY \x01\x02 garbage")
        with pytest.raises(ftplib.error_perm, match="550"):
            ftp.sendcmd("MKD NEWDIR")
    finally:
        ftp.quit()
    assert emu.refused_uploads == 3
    # garbage on the FTP control connection: an error reply, and the server still serves
    s = socket.create_connection(("127.0.0.1", emu.ports["ftp_port"]), timeout=5)
    try:
        s.recv(1024)
        s.sendall(b"\xff\xfe\x00garbage" * 100 + b"\r\n")
        assert s.recv(1024)[:1] in (b"5", b"")
    finally:
        s.close()
    with _client(emu) as c:
        assert c.list_jobs() == ["AAA.JBI"]


def test_callbacks_arc_segments_progress_and_hold(tmp_path, layer):
    lj, pts = layer
    written = write_layer_job(lj)
    with Dx200Emulator(time_scale=10.0, jobs_dir=tmp_path / "JOB") as emu:
        arcs, segs, prog = [], [], []
        emu.on_arc(arcs.append)
        emu.on_segment(segs.append)
        emu.on_progress(prog.append)
        emu.on_progress(lambda s: 1 / 0)                     # a broken callback does not stop the controller
        c = _client(emu)
        for f, text in written.files.items():
            c.upload_job(f, text)
        with c:
            c.svon(True)
            c.start(written.main)
            c.wait_until(lambda s: s.running, 5, 0.01)
            time.sleep(1.2)                                   # about 12 s of controller time: mid-layer
            c.hold(True)
            st = c.rstats()
            assert st.hold and not st.running
            held = emu.snapshot()
            time.sleep(0.3)
            later = emu.snapshot()
            assert later.line == held.line and later.time_s > held.time_s
            c.hold(False)
            c.start()                                         # resume the held job
            c.wait_until(lambda s: not s.running, 60, 0.05)
    job = parse_job(written.files[written.main + ".JBI"])
    arcon = next(i.index for i in job.instructions if i.op == "ARCON")
    arcof = next(i.index for i in job.instructions if i.op == "ARCOF")
    # the hold put the arc out where the torch was; the resume struck it again there with the ARCON's condition
    assert [(a.on, a.line, a.condition, a.reason) for a in arcs] == [
        (True, arcon, 216, "ARCON"), (False, held.line, None, "hold"), (True, held.line, 216, "resume"),
        (False, arcof, None, "ARCOF")]
    assert 0.0 < arcs[1].fraction < 1.0 and arcs[2].fraction == pytest.approx(arcs[1].fraction, abs=1e-12)
    welding = set(written.segment_lines)     # the approach and retract are MOVLs too
    movl_ends = [s for s in segs if s.kind == "end" and (s.job, s.line) in welding]
    assert [s.line for s in movl_ends] == [line for _, line in written.segment_lines]
    chord = 2 * RADIUS_MM * math.sin(math.pi / 48)
    for s in movl_ends:
        # the job holds pulses: ~1/1000 deg per pulse is ~0.03 mm at the torch, so the chord is met to 0.05 mm
        assert s.length_mm == pytest.approx(chord, abs=0.05)
        assert s.duration_s == pytest.approx(s.length_mm / s.speed, rel=1e-12)
    assert arcs[0].time_s <= movl_ends[0].time_s - movl_ends[0].duration_s + 1e-9
    welding = [p for p in prog if arcon < p.line < arcof]
    assert welding and all(p.arc_on for p in welding) and not any(p.arc_on for p in prog if p.line < arcon)
    for a, b in zip(prog, prog[1:]):
        if a.line == b.line:
            assert b.fraction >= a.fraction
    assert any(held.line == s.line for s in movl_ends)


def test_parent_job_calls_its_parts_in_order(tmp_path, layer):
    lj, _ = layer
    written = write_layer_job(lj, WriterConfig(max_lines=40))
    assert len(written.files) >= 4
    with Dx200Emulator(time_scale=50.0, jobs_dir=tmp_path / "JOB") as emu:
        segs = _upload_and_run(emu, written)
        with _client(emu) as c:
            final = c.rposj()
    got = [(s.job, s.line) for s in segs if s.kind == "end" and (s.job, s.line) in set(written.segment_lines)]
    assert got == written.segment_lines
    assert final[:6] == list(dx.rad_to_pulses(lj.retract_robot_q, "MA2010"))


def test_start_refuses_a_job_whose_child_is_missing(tmp_path, layer):
    lj, _ = layer
    written = write_layer_job(lj, WriterConfig(max_lines=40))
    with Dx200Emulator(jobs_dir=tmp_path / "JOB") as emu:
        c = _client(emu)
        c.upload_job(written.main + ".JBI", written.files[written.main + ".JBI"])
        with c:
            c.svon(True)
            with pytest.raises(Exception, match="2090.*not found"):
                c.start(written.main)
            assert not c.rstats().running


def test_segment_length_is_the_torch_chord_in_the_frame_of_the_move(layer):
    kin = CellKinematics.from_urdf()
    lj, _ = layer
    chord = 2 * RADIUS_MM * math.sin(math.pi / 48)           # the circle the layer's joints were solved for
    for k in range(0, 48, 7):
        a = (lj.robot_q[k], lj.robot_q[k + 1], lj.station_q[k], lj.station_q[k + 1])
        assert kin.segment_length(*a) == pytest.approx(chord, abs=1e-6)
    # coordinated: with the table turning under a still torch, the relative path is the table's arc,
    # a chord of the circle the torch point describes about the turntable axis (z of the table frame)
    rq = lj.robot_q[0]
    sq0, sq1 = np.array([0.0, 0.0]), np.array([0.0, 0.1])
    assert kin.segment_length(rq, rq, sq0, sq1) == 0.0
    p_ST = kin.torch_pose(rq, sq0, coordinated=True)[:3, 3]
    expect = 2 * math.hypot(p_ST[0], p_ST[1]) * math.sin(0.05)
    assert expect > 10.0
    assert kin.segment_length(rq, rq, sq0, sq1, coordinated=True) == pytest.approx(expect, rel=1e-9)


def test_pose_interpolation_is_linear_in_position_and_even_in_rotation(layer):
    from arcloop import core
    model = cell_model()
    lj, _ = layer
    X0, X1 = torch_pose(model, lj.approach_robot_q), torch_pose(model, lj.robot_q[20])

    def angle(R: np.ndarray) -> float:
        return math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))
    assert np.allclose(core.interpolate_pose(X0, X1, 0.0), X0, atol=1e-12)
    assert np.allclose(core.interpolate_pose(X0, X1, 1.0), X1, atol=1e-12)
    full = angle(X0[:3, :3].T @ X1[:3, :3])
    assert full > 0.01
    for s in (0.25, 0.5, 0.8):
        X = np.asarray(core.interpolate_pose(X0, X1, s))
        assert np.allclose(X[:3, 3], (1 - s) * X0[:3, 3] + s * X1[:3, 3], atol=1e-9)
        assert np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-12) and X[3].tolist() == [0, 0, 0, 1]
        assert angle(X0[:3, :3].T @ X[:3, :3]) == pytest.approx(s * full, abs=1e-9)
        assert angle(X[:3, :3].T @ X1[:3, :3]) == pytest.approx((1 - s) * full, abs=1e-9)


def test_a_linear_tick_in_one_core_call_is_the_three_call_path(layer):
    """core.tcp_linear_joints (TcpLinearPath.at's one call) against interpolate_pose, the table's forward
    kinematics and one IK attempt called one by one: the same joints, world and coordinated moves, and
    None where the single attempt fails (counted by TcpLinearPath)."""
    from arcloop import core
    from arcloop.twin.dx200.kinematics import TcpLinearPath

    kin = CellKinematics.from_urdf()
    lj, _ = layer
    path = TcpLinearPath(kin)
    checked = 0
    for k in range(0, 40, 6):
        rq0, rq1, sq0, sq1 = lj.robot_q[k], lj.robot_q[k + 1], lj.station_q[k], np.asarray(lj.station_q[k]) + [0.0, 0.05]
        for coordinated in (False, True):
            move = path.prepare(rq0, rq1, sq0, sq1, coordinated)
            for s in (0.0, 0.3, 0.9):
                sq = sq0 + s * (sq1 - sq0)
                X_W = kin.X_WFrame(sq, coordinated) @ np.asarray(core.interpolate_pose(move.X0, move.X1, s))
                want, info = core.inverse_kinematics(kin.model, "ma2010", X_W, rq0, max_retries=0)
                got = path.at(move, s, sq, rq0)
                if info["status"] == "solved":
                    assert got is not None and np.abs(got - want).max() < 1e-12
                    checked += 1
                else:
                    assert got is None
    assert checked >= 30 and path.ik_failures == 0
    far = np.eye(4)
    far[:3, 3] = [9000.0, 0.0, 0.0]                 # out of the MA2010's reach
    assert path.at(type(move)(False, far, far), 0.5, sq0, rq0) is None and path.ik_failures == 1


def test_cli_rejects_bad_flags_and_a_taken_port():
    env = {**os.environ, "PYTHONPATH": str(PKG)}
    r = subprocess.run([sys.executable, "-m", "arcloop", "twin", "dx200", "--state-to", "nowhere"], env=env,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "HOST:PORT" in r.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        r = subprocess.run([sys.executable, "-m", "arcloop", "twin", "dx200", "--state-to", "none",
                            "--command-port", str(taken.getsockname()[1])], env=env, capture_output=True, text=True,
                           timeout=30)
    assert r.returncode == 1 and "cannot bind" in r.stderr


def test_a_planned_bent_tube_layer_runs_with_the_plans_segment_lengths(tmp_path):
    """End to end with the planner: layer 5 of the 45 degree bent tube, joints from the planner's IK,
    durations in the emulator = the plan's nominal torch-path chord / V (an independent reference)."""
    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    layer = 5
    lj = layer_job_from_plan(plan, layer)
    written = write_layer_job(lj, WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0))
    pi, si = plan.traversal(layer)
    chords = np.linalg.norm(np.diff(plan.p_P[layer][pi], axis=0), axis=1)
    with Dx200Emulator(time_scale=50.0, jobs_dir=tmp_path / "JOB") as emu:
        segs = _upload_and_run(emu, written)
    movl = [s for s in segs if s.kind == "end" and (s.job, s.line) in set(written.segment_lines)]
    assert [s.line for s in movl] == [line for _, line in written.segment_lines]
    v = np.array([s.speed for s in movl])
    assert np.allclose(v, np.floor(plan.v_nom[layer][si] * 10 + 0.5) / 10, atol=1e-9)
    durations = np.array([s.duration_s for s in movl])
    assert np.allclose(durations, chords / v, rtol=0.02)
    assert np.allclose(np.array([s.length_mm for s in movl]), chords, atol=0.05)


@pytest.mark.parametrize("interpolation", ["tcp", "joint"])
def test_movl_moves_the_torch_on_a_straight_line(tmp_path, interpolation):
    """R1-S1-SAMPLE's MOVL C00002 is a long move (J2 about 8 deg): with TCP interpolation every sample
    lies on the chord between the end poses (URDF FK); joint interpolation leaves it by millimetres."""
    job = parse_job((FIX / "R1-S1-SAMPLE.JBI").read_text())
    movl = next(i for i in job.instructions if i.op == "MOVL")
    with Dx200Emulator(time_scale=400.0, jobs_dir=tmp_path / "JOB", interpolation=interpolation) as emu:
        prog = []
        emu.on_progress(lambda p: prog.append(p) if p.line == movl.index else None)
        c = _client(emu)
        c.upload_job(FIX / "R1-S1-SAMPLE.JBI")
        with c:
            c.svon(True)
            _run(c, job.name, timeout_s=30)
    model = cell_model()
    fk = lambda q: torch_pose(model, q)[:3, 3]  # noqa: E731
    p0 = fk(dx.pulses_to_rad(np.array(job.position("C00001").values), "MA2010"))
    p1 = fk(dx.pulses_to_rad(np.array(job.position("C00002").values), "MA2010"))
    mid = [p for p in prog if 0.05 < p.fraction < 0.95]
    assert len(mid) >= 5
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    dev = [np.linalg.norm((fk(p.robot_q) - p0) - np.dot(fk(p.robot_q) - p0, u) * u) for p in mid]
    along = [np.dot(fk(p.robot_q) - p0, u) / np.linalg.norm(p1 - p0) for p in mid]
    if interpolation == "tcp":
        assert max(dev) < 0.01 and emu.tcp_path.ik_failures == 0
        assert np.allclose(along, [p.fraction for p in mid], atol=1e-4)     # constant speed along the line
    else:
        assert max(dev) > 1.0


def test_motion_arc_time_counts_motion_and_arc_not_the_dwell(tmp_path, layer):
    """The controller time speedup_over_real_time counts: every motion step's duration (the welding moves,
    the approach and retract), not the layer job's TIMER dwell before the arc nor the time between jobs."""
    import dataclasses

    lj, _ = layer
    written = write_layer_job(dataclasses.replace(lj, dwell_s=3.0))
    with Dx200Emulator(time_scale=200.0, jobs_dir=tmp_path / "JOB") as emu:
        segs = _upload_and_run(emu, written)
        ends = [s for s in segs if s.kind == "end"]
        motion = sum(s.duration_s for s in ends if s.op != "TIMER")
        dwell = sum(s.duration_s for s in ends if s.op == "TIMER")
        assert dwell == pytest.approx(3.0, abs=1e-9) and motion > 10.0
        assert emu.motion_arc_time == pytest.approx(motion, abs=1e-6)
        assert emu.sim_time >= motion + dwell - 1e-6


def test_a_wait_job_run_again_is_seen_running_every_time(tmp_path, monkeypatch):
    """The IR interpass rule runs one wait job (a TIMER, nothing else) again and again: its cursor already
    stands on the job's END at every START after the first, so only seeing it run proves it ran. The dwell
    clock keeps the usual pace until a status read has seen the job running: at time scale 100 and a dwell
    100 x faster, a 10 s wait (1 ms of wall, time-compressed) is seen running and ends at its END every
    time; a wait nobody polls still gets the faster clock after DWELL_UNSEEN_WALL_S."""
    from arcloop.inform.writer import write_dwell_job
    from arcloop.loop.job_watch import watch_job
    from arcloop.loop.sequencer import end_line_of
    from arcloop.twin.dx200.state_stream import DWELL_UNSEEN_WALL_S

    written = write_dwell_job("PART_W001", 10.0)
    with Dx200Emulator(time_scale=100.0, dwell_time_scale=1e4, jobs_dir=tmp_path / "JOB") as emu:
        emu.idle_clock = False
        c = _client(emu)
        for f, text in written.files.items():
            c.upload_job(f, text)
        with c:
            end = end_line_of(written.files["PART_W001.JBI"], "PART_W001")
            verdicts = [watch_job(c, "PART_W001", end, timeout_s=10.0) for _ in range(6)]
            assert all(v.ok for v in verdicts), [v.as_dict() for v in verdicts]
            assert [v.evidence for v in verdicts[1:]] == ["running seen"] * 5
            # each wait's 10 s, and per job at most a few clock steps (52 ms at 100x) past its start and end
            assert 60.0 <= emu.sim_time < 60.0 + 6 * 0.3
            # a first poll late by 20 ms of wall (a loaded host): the wait still runs at the usual pace (10 s at
            # 100x: 0.1 s), so the poll sees it running; the faster dwell (1 ms) would have ended it unseen. The
            # unseen bound held off meanwhile, so a test process slept longer than it by its host still tests this
            from arcloop.twin.dx200 import state_stream

            monkeypatch.setattr(state_stream, "DWELL_UNSEEN_WALL_S", 5.0)
            for _ in range(3):
                c.start("PART_W001")
                time.sleep(0.02)
                assert c.rstats().running
                deadline = time.monotonic() + 5.0
                while c.rstats().running and time.monotonic() < deadline:
                    time.sleep(0.002)
                q = c.rjseq()
                assert (q.job, q.line) == ("PART_W001", end)
            monkeypatch.undo()
            # nobody polls: the usual pace for DWELL_UNSEEN_WALL_S, then the dwell's (60 s: 0.6 s at 100x alone)
            long = write_dwell_job("PART_W002", 60.0)
            c.upload_job("PART_W002.JBI", long.files["PART_W002.JBI"])
            t0, sim0 = time.monotonic(), emu.sim_time
            c.start("PART_W002")
            while emu.sim_time < sim0 + 59.9 and time.monotonic() - t0 < 5.0:
                time.sleep(0.005)
            assert emu.sim_time >= sim0 + 59.9
            assert time.monotonic() - t0 < DWELL_UNSEEN_WALL_S + 0.3


def _run_collecting(tmp_path: Path, written, dwell_time_scale: float | None) -> tuple[list, list[tuple[int, bool]], float]:
    """Runs ``written`` with the state stream on: (segment events, (clock ms, running) per packet, the
    motion-and-arc time)."""
    with state_packets() as (port, packets):
        with Dx200Emulator(time_scale=20.0, dwell_time_scale=dwell_time_scale, jobs_dir=tmp_path / "JOB",
                           state_to=("127.0.0.1", port)) as emu:
            segs = _upload_and_run(emu, written)
            motion_arc = emu.motion_arc_time
        time.sleep(0.1)
    return [s for s in segs if s.kind == "end"], packets, motion_arc


def test_a_dwell_runs_faster_in_longer_steps_and_the_controller_times_stay(tmp_path, layer):
    """dwell_time_scale: while the controller only counts a TIMER down with the arc off, the clock takes
    longer steps at the faster scale; every step's controller time, the motion-and-arc time and the motion's
    packet spacing are those of a run without it."""
    import dataclasses

    lj, _ = layer
    written = write_layer_job(dataclasses.replace(lj, dwell_s=30.0))
    ends0, packets0, arc0 = _run_collecting(tmp_path / "a", written, None)
    ends1, packets1, arc1 = _run_collecting(tmp_path / "b", written, 2000.0)
    assert [(e.op, e.line) for e in ends0] == [(e.op, e.line) for e in ends1]
    # the job starts when START arrives (the clock runs between jobs here): times from the first step's end
    assert np.allclose([e.time_s - ends0[0].time_s for e in ends0], [e.time_s - ends1[0].time_s for e in ends1],
                       atol=1e-9)
    assert arc1 == pytest.approx(arc0, abs=1e-9)
    timer = next(e for e in ends1 if e.op == "TIMER")
    t0_ms, t1_ms = (timer.time_s - timer.duration_s) * 1e3, timer.time_s * 1e3

    def gaps(packets, inside: bool) -> np.ndarray:
        clocks = np.array([c for c, run in packets if run], float)
        d, mid = np.diff(clocks), clocks[1:]
        sel = (mid > t0_ms + 1000) & (mid < t1_ms - 1000) if inside else (mid > t1_ms + 100)
        return d[sel]

    # at most 2000 packets per wall second: time scale 20 is a step of ceil(250 * 20 / 2000) = 3 ticks (12 ms);
    # the dwell at 2000, 250 ticks (1 s)
    assert set(gaps(packets0, True)) == {12.0} and set(gaps(packets0, False)) == {12.0}
    assert set(gaps(packets1, True)) == {1000.0}
    assert set(gaps(packets1, False)) == {12.0}      # the welding after the dwell: the usual steps
    with pytest.raises(ValueError, match="dwell_time_scale"):
        Dx200Emulator(time_scale=20.0, dwell_time_scale=10.0)


def test_the_stream_decimates_to_the_daemons_joint_gap_at_most(tmp_path):
    """Above max_packet_rate_hz the clock puts several 4 ms ticks into one step, but never more than
    MAX_STEP_TICKS (52 ms: the daemon interpolates the joints across 0.1 s at most): at a high time scale the
    packets keep their controller-time spacing and come faster in wall time instead."""
    from arcloop.twin.dx200.state_stream import MAX_STEP_TICKS, TICK_S

    assert MAX_STEP_TICKS * TICK_S < 0.1
    for time_scale, ticks in ((4.0, 1), (40.0, 5), (100.0, 13), (400.0, MAX_STEP_TICKS), (1000.0, MAX_STEP_TICKS)):
        emu = Dx200Emulator(time_scale=time_scale, max_packet_rate_hz=2000.0, jobs_dir=tmp_path / "JOB")
        assert emu._clock.dt == pytest.approx(ticks * TICK_S), time_scale
