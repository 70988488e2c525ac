"""The twin's faults (arcloop.twin.faults): each kind fires once, when the faulted layer's weld job starts
its middle welding move (ftp-refuse: at its upload), and does what the controller or the cell would; the
fault record keeps a second twin (a resumed build) from firing it again. The twin cell runs its real
emulator, driven over the DX200 protocols on 127.0.0.1; the camera and twin/status go over Zenoh; the
``arcloop twin run`` CLI is run as a process."""
from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from arcloop.config.cell import load_cell_config
from arcloop.config.process import load_process
from _dx200_layer import state_packets
from arcloop.dx200.client import Dx200Client, JobRejected
from arcloop.inform import WriterConfig, layer_job_from_plan, parse_job, write_layer_job
from arcloop.plan import planner
from arcloop.twin.cell import TwinCell, TwinSettings, welding_lines
from arcloop.twin.faults import ALARM_TEXT, KINDS, Fault, FaultRecord, parse_fault
from arcloop.twin.plant import default_plant_params
from arcloop.util.paths import REPO

pytestmark = pytest.mark.filterwarnings("ignore:The (asyncore|asynchat) module is deprecated:DeprecationWarning")
WRITER = WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0)
LAYER = 1
PKG = Path(__file__).resolve().parents[1]


def test_fault_text_parses_and_names_the_kinds():
    assert parse_fault("alarm@3") == Fault("alarm", 3) and str(Fault("camera-loss", 12)) == "camera-loss@12"
    assert parse_fault(" Pendant-Hold@0 ") == Fault("pendant-hold", 0)
    assert KINDS == ("alarm", "pendant-hold", "estop", "state-loss", "camera-loss", "ftp-refuse")
    for bad in ("alarm", "alarm@", "alarm@-1", "alarm@x", "meltdown@2", "@2"):
        with pytest.raises(ValueError, match=f"fault '{bad}'.*alarm, pendant-hold, estop, state-loss"):
            parse_fault(bad)


def test_a_fault_record_that_is_not_one_is_refused_naming_the_file(tmp_path):
    p = tmp_path / "faults.json"
    p.write_text('{"kind": "alarm"}')
    with pytest.raises(ValueError, match=f"{p}: not a fault record"):
        FaultRecord(p)
    p.write_text("[{")
    with pytest.raises(ValueError, match=f"{p}: not a fault record"):
        FaultRecord(p)


@pytest.fixture(scope="module")
def plan():
    return planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))


@pytest.fixture(scope="module")
def jobs(plan):
    return {k: write_layer_job(layer_job_from_plan(plan, k), WRITER) for k in (LAYER, LAYER + 1)}


class _Zenoh:
    """Two Zenoh peers on loopback: the twin's and a listener's (frames, twin/status)."""

    def __init__(self, cell: str) -> None:
        from arcloop.bus.keys import Keys
        from arcloop.bus.session import open_session
        from arcloop.config.cell import ZenohConfig
        from arcloop.util.netutil import free_tcp_port

        port = free_tcp_port()
        self.keys = Keys(cell)
        self.a = open_session(ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
        self.b = open_session(ZenohConfig(mode="peer", connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
        self.frames: list[bytes] = []
        self.sub = self.b.declare_subscriber(self.keys.camera_frame, lambda s: self.frames.append(s.payload.to_bytes()))
        time.sleep(0.3)

    def status(self) -> dict:
        from arcloop.bus.session import get_json

        deadline = time.monotonic() + 5
        while True:
            got = get_json(self.b, self.keys.twin_status, timeout_s=2.0)
            if got or time.monotonic() > deadline:
                assert got, "twin/status did not answer"
                return got[0]
            time.sleep(0.1)

    def close(self) -> None:
        self.sub.undeclare()
        self.b.close()
        self.a.close()


def _client(cell: TwinCell) -> Dx200Client:
    return Dx200Client("127.0.0.1", cell.emu.ports["command_port"], cell.emu.ports["ftp_port"], timeout_s=3.0)


def _upload(c: Dx200Client, written) -> None:
    for f, text in written.files.items():
        c.upload_job(f, text)


def _run(c: Dx200Client, name: str) -> None:
    c.start(name)
    c.wait_until(lambda s: not s.running, 60, 0.02)


def _end_line(written) -> int:
    job = parse_job(written.files[written.main + ".JBI"])
    return next(i.index for i in job.instructions if i.op == "END")


@pytest.mark.parametrize("kind", ["alarm", "pendant-hold", "estop", "state-loss", "camera-loss"])
def test_a_fault_fires_once_when_its_layers_weld_job_starts_its_middle_move(tmp_path, plan, jobs, kind):
    record = tmp_path / "twin_faults_fired.json"
    cfg = load_cell_config(REPO / "config/cell.yaml")
    rx_stack = contextlib.ExitStack()
    port, packets = rx_stack.enter_context(state_packets()) if kind == "state-loss" else (None, [])
    z = _Zenoh(cfg.cell) if kind == "camera-loss" else None
    cell = TwinCell(cfg, plan, default_plant_params(), z.a if z else None,
                    ("127.0.0.1", port) if port else None, TwinSettings(time_scale=60.0),
                    faults=[Fault(kind, LAYER), Fault("alarm", 50)], fault_record=record)
    w, other = jobs[LAYER], jobs[LAYER + 1]
    lines = welding_lines(parse_job(w.files[w.main + ".JBI"]), plan.n_segments)
    trigger = lines[plan.n_segments // 2]
    try:
        cell.start() if z else cell.emu.start()
        with _client(cell) as c:
            _upload(c, other)
            _upload(c, w)
            c.svon(True)
            _run(c, other.main)                                       # another layer: nothing fires
            assert cell.status()["faults_fired"] == [] and not record.exists()
            frames_before = len(z.frames) if z else 0
            t0 = time.monotonic()
            _run(c, w.main)
            wall = time.monotonic() - t0
            pos, st = c.rjseq(), c.rstats()
            alarm = c.read_alarm()
            status = z.status() if z else cell.status()
            # it fired once, at the middle welding move of its layer, and is recorded
            fired = json.loads(record.read_text())
            assert [(f["kind"], f["layer"], f["job"], f["line"]) for f in fired] == [(kind, LAYER, w.main, trigger)]
            assert status["faults_fired"] == fired and status["faults_armed"] == ["alarm@50"]
            t_fault = fired[0]["time_s"]
            if kind in ("alarm", "pendant-hold", "estop"):
                # the job stopped at the move it fired on; the twin deposited the layer up to there
                assert pos.job == w.main and pos.line == trigger and not st.running
                pi, si = plan.traversal(LAYER)
                seg_len = cell.plant.segment_length_mm[si]
                part = status["partial_layers"][str(LAYER)]
                assert part["welded_mm"] == pytest.approx(seg_len[: plan.n_segments // 2].sum(), rel=1e-12)
                assert part["reason"] == {"alarm": "alarm", "pendant-hold": "hold", "estop": "estop"}[kind]
                if kind == "alarm":
                    assert "ALARM" in st.flags and not st.servo_on and alarm == ALARM_TEXT
                    c.reset()
                elif kind == "pendant-hold":
                    assert {"HOLD_PENDANT", "SERVO_ON"} <= st.flags and alarm is None
                    c.hold(False)
                else:
                    assert not st.servo_on and alarm is None and not st.flags & {"ALARM", "HOLD_PENDANT"}
                c.svon(False)                                         # what the supervisor does
                c.svon(True)
            else:
                # the controller ran on: the job reached its END, the whole layer is deposited
                assert (pos.job, pos.line) == (w.main, _end_line(w)) and str(LAYER) not in status["partial_layers"]
                if kind == "state-loss":
                    time.sleep(0.2)
                    last_clock = max(clk for clk, _ in packets)
                    assert last_clock <= t_fault * 1000 + 50, (last_clock, t_fault)   # nothing after the fault
                    assert cell.emu.sim_time * 1000 > last_clock + 5000        # while the job went on for seconds
                else:
                    from arcloop.bus import frames
                    heads = [frames.decode_frame(m)[0] for m in z.frames[frames_before:]]
                    assert heads and max(h.timestamp_ns for h in heads) <= (t_fault + 0.1) * 1e9
                    assert status["camera_lost"] is True and cell.emu.gate is None
                    # the clock never waited for the camera that was gone (a stuck gate would stall every
                    # clock step for 2 s: the job would not have finished)
                    assert status["camera_stalls"] == 0 and wall < 30
            _run(c, w.main)                                           # the same job again: it does not fire twice
            assert c.rjseq().line == _end_line(w) and len(json.loads(record.read_text())) == 1
    finally:
        cell.stop() if z else cell.emu.stop()
        if z:
            z.close()
        rx_stack.close()
    # a second twin on the same record (a resumed build): the fault is not armed again
    again = TwinCell(cfg, plan, default_plant_params(), None, None, TwinSettings(time_scale=100.0),
                     faults=[Fault(kind, LAYER)], fault_record=record)
    assert again.status()["faults_armed"] == []
    again.emu.start()
    try:
        with _client(again) as c:
            _upload(c, w)
            c.svon(True)
            _run(c, w.main)
            assert c.rjseq().line == _end_line(w)
    finally:
        again.emu.stop()
    assert len(json.loads(record.read_text())) == 1


def test_ftp_refuse_refuses_the_layers_weld_job_once(tmp_path, plan, jobs):
    record = tmp_path / "faults.json"
    cell = TwinCell(load_cell_config(REPO / "config/cell.yaml"), plan, default_plant_params(), None, None,
                    TwinSettings(time_scale=100.0), faults=[parse_fault(f"ftp-refuse@{LAYER}")], fault_record=record)
    w, other = jobs[LAYER], jobs[LAYER + 1]
    fname = w.main + ".JBI"
    cell.emu.start()
    try:
        with _client(cell) as c:
            _upload(c, other)                                   # another layer's job goes through
            cam = f"{plan.part_name.upper()}_C{LAYER:03d}"
            from _dx200_layer import camera_job_text
            c.upload_job(cam, camera_job_text(cam, cell.camera_q[LAYER]))    # so does the layer's camera job
            with pytest.raises(JobRejected, match=f"550 JOB REJECTED {fname}: .*twin fault ftp-refuse@{LAYER}"):
                c.upload_job(fname, w.files[fname])
            assert fname not in c.list_jobs()
            c.upload_job(fname, w.files[fname])                 # once only
            assert fname in c.list_jobs()
    finally:
        cell.emu.stop()
    fired = json.loads(record.read_text())
    assert [(f["kind"], f["layer"], f["job"], f["line"]) for f in fired] == [("ftp-refuse", LAYER, w.main, 0)]
    assert cell.status()["faults_fired"] == fired


def _ready_line(proc: subprocess.Popen, timeout: float) -> dict:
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
    raise AssertionError(f"twin run did not report ready: {buf!r} {proc.stderr.read() if proc.poll() is not None else ''}")


def test_twin_run_arms_its_faults_and_a_restart_on_the_record_does_not_repeat_them(tmp_path, plan, jobs):
    from arcloop.util.netutil import free_tcp_port

    plan_path = plan.save(tmp_path / "plan.npz")
    port = free_tcp_port()
    cfg = yaml.safe_load((REPO / "config/cell.yaml").read_text())
    cfg["cell"] = f"faults{port}"
    cfg["zenoh"] = {"mode": "peer", "listen": [f"tcp/127.0.0.1:{port}"], "connect": [], "multicast_scouting": False,
                    "allow_plain": True}   # the twin alone on loopback, as in its own tests
    cfg_path = tmp_path / "cell.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    record = tmp_path / "run" / "twin_faults_fired.json"
    env = {**os.environ, "PYTHONPATH": str(PKG)}
    # (the options after `twin`: a subcommand's defaults override the top level's)
    base = [sys.executable, "-m", "arcloop", "twin", "--log-level", "warning", "--config", str(cfg_path), "run",
            "--plan", str(plan_path), "--time-scale", "100", "--fault-record", str(record)]
    bad = subprocess.run(base + ["--fault", "meltdown@1"], env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "expected KIND@LAYER" in bad.stderr and "ftp-refuse" in bad.stderr
    w = jobs[LAYER]

    def twin_run(*faults: str) -> tuple[dict, dict]:
        """Starts `twin run`, runs the layer's job, returns (RSTATS flags and RJSEQ line, twin/status)."""
        from arcloop.bus.keys import Keys
        from arcloop.bus.session import get_json, open_session
        from arcloop.config.cell import ZenohConfig

        args = [a for f in faults for a in ("--fault", f)]
        proc = subprocess.Popen(base + args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        s = None
        try:
            info = _ready_line(proc, 60)
            with Dx200Client("127.0.0.1", info["command_port"], info["ftp_port"], timeout_s=3.0) as c:
                _upload(c, w)
                c.svon(True)
                _run(c, w.main)
                seen = {"flags": sorted(c.rstats().flags), "line": c.rjseq().line, "alarm": c.read_alarm()}
            s = open_session(ZenohConfig(mode="peer", connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
            deadline = time.monotonic() + 10
            got = []
            while not got and time.monotonic() < deadline:
                got = get_json(s, Keys(cfg["cell"]).twin_status, timeout_s=2.0)
            assert got, "twin/status did not answer"
            return seen, got[0]
        finally:
            if s is not None:
                s.close()
            proc.send_signal(signal.SIGTERM)
            try:
                assert proc.wait(15) == 0, proc.stderr.read()
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
                raise

    seen, status = twin_run(f"alarm@{LAYER}", f"estop@{LAYER + 5}")
    n = plan.n_segments
    trigger = welding_lines(parse_job(w.files[w.main + ".JBI"]), n)[n // 2]
    assert "ALARM" in seen["flags"] and "SERVO_ON" not in seen["flags"] and seen["alarm"] == ALARM_TEXT
    assert seen["line"] == trigger
    assert [(f["kind"], f["layer"], f["line"]) for f in status["faults_fired"]] == [("alarm", LAYER, trigger)]
    assert status["faults_armed"] == [f"estop@{LAYER + 5}"] and status["partial_layers"][str(LAYER)]["reason"] == "alarm"
    assert json.loads(record.read_text()) == status["faults_fired"]
    # the resumed build's twin: same record, same faults: the alarm does not fire again
    seen, status = twin_run(f"alarm@{LAYER}", f"estop@{LAYER + 5}")
    assert "ALARM" not in seen["flags"] and seen["line"] == _end_line(w) and seen["alarm"] is None
    assert status["faults_fired"] == [] and status["faults_armed"] == [f"estop@{LAYER + 5}"]
    assert len(json.loads(record.read_text())) == 1
