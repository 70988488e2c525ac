"""DX200 client: the state packet agrees byte for byte with the C++ definition; commands, refusals,
timeouts and uploads against the emulator (127.0.0.1, free ports)."""
from __future__ import annotations

import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from arcloop.dx200 import constants as dx
from arcloop.dx200.client import (Dx200Client, Dx200Error, Dx200Refused, Dx200State, JobRejected, StateReceiver,
                                  decode_state, encode_state)
from arcloop.inform import ValidationConfig
from arcloop.twin.dx200.emulator import Dx200Emulator
from conftest import FIXTURES

core = pytest.importorskip("arcloop.core")
# pyftpdlib (the emulator's FTP server) imports asyncore/asynchat, deprecated in 3.11
pytestmark = pytest.mark.filterwarnings("ignore:The (asyncore|asynchat) module is deprecated:DeprecationWarning")
FIX = FIXTURES / "inform"


# ---- the packet: Python and C++ agree ---------------------------------------------------------------
def _random_packets(n: int, seed: int = 7) -> list[bytes]:
    rng = np.random.default_rng(seed)
    return [rng.integers(-2**31, 2**31, size=34, dtype=np.int64).astype("<i4").tobytes() for _ in range(n)]


def test_python_and_cpp_decode_every_field_alike():
    assert core.DX200_STATE_BYTES == dx.STATE_BYTES == 136
    for data in _random_packets(100):
        py, cc = decode_state(data), core.decode_dx200_state(data)
        words = struct.unpack("<34i", data)
        assert py.clock == cc.clock == words[0]
        assert py.flags == cc.flags == words[16] & 0xFFFFFFFF
        assert py.job_line == cc.job_line == words[18] and py.job_step == cc.job_step == words[19]
        for name, (a, b) in (("robot1_pulses", (2, 8)), ("robot2_pulses", (8, 14)), ("station_pulses", (14, 16)),
                             ("robot1_deg_e4", (20, 26)), ("robot2_deg_e4", (26, 32)), ("station_deg_e4", (32, 34))):
            assert list(getattr(py, name)) == list(np.asarray(getattr(cc, name)).ravel()) == list(words[a:b]), name
        assert np.allclose(py.robot1_rad(), np.asarray(cc.robot1_rad()).ravel(), rtol=1e-14, atol=1e-15)
        assert np.allclose(py.station_rad(), np.asarray(cc.station_rad()).ravel(), rtol=1e-14, atol=1e-15)
        # both encoders give back the same bytes
        assert encode_state(py) == data == core.encode_dx200_state(cc)


def test_encoders_agree_on_a_state_built_field_by_field():
    s = Dx200State(clock=123456, robot1_pulses=np.array([1, -2, 3, -4, 5, -6]), station_pulses=np.array([-7, 8]),
                   flags=dx.FLAG_RUNNING | dx.FLAG_SERVO_ON, job_line=17, job_step=15,
                   robot1_deg_e4=np.array([900000, 0, 0, 0, 0, -1]), station_deg_e4=np.array([1, 2]))
    c = core.Dx200State()
    c.clock, c.flags, c.job_line, c.job_step = 123456, dx.FLAG_RUNNING | dx.FLAG_SERVO_ON, 17, 15
    c.robot1_pulses = np.array([1, -2, 3, -4, 5, -6], np.int32)
    c.station_pulses = np.array([-7, 8], np.int32)
    c.robot1_deg_e4 = np.array([900000, 0, 0, 0, 0, -1], np.int32)
    c.station_deg_e4 = np.array([1, 2], np.int32)
    assert encode_state(s) == core.encode_dx200_state(c)
    assert c.running and c.servo_on and s.running and s.servo_on
    assert s.flag_names() == ["RUNNING", "SERVO_ON"]
    assert s.robot1_rad()[0] == pytest.approx(np.pi / 2, abs=1e-12)
    s.flags = 0x80000000 | dx.FLAG_HOLD           # the top bit survives both ways
    assert decode_state(encode_state(s)).flags == s.flags


def test_wrong_sizes_are_errors_on_both_sides():
    for n in (0, 135, 137, 272):
        with pytest.raises(ValueError, match="136"):
            decode_state(b"\0" * n)
        with pytest.raises(ValueError, match="136"):
            core.decode_dx200_state(b"\0" * n)


def test_receiver_skips_bad_datagrams():
    with StateReceiver("127.0.0.1", 0) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        good = encode_state(Dx200State(clock=42, job_line=3))
        tx.sendto(b"short", ("127.0.0.1", rx.port))
        tx.sendto(good, ("127.0.0.1", rx.port))
        s = rx.recv(2.0)
        assert s is not None and s.clock == 42 and s.job_line == 3 and rx.bad_packets == 1
        assert rx.recv(0.05) is None


# ---- the client against the emulator ----------------------------------------------------------------
@pytest.fixture
def emu(tmp_path):
    e = Dx200Emulator(time_scale=50.0, jobs_dir=tmp_path / "JOB",
                      validation=ValidationConfig(v_max_mm_s=17.0), payload_timeout_s=0.5)
    e.start()
    yield e
    e.stop()


def _client(e: Dx200Emulator, **kw) -> Dx200Client:
    return Dx200Client("127.0.0.1", e.ports["command_port"], e.ports["ftp_port"], timeout_s=kw.pop("timeout_s", 3.0),
                       **kw)


def test_commands_and_refusals(emu):
    with _client(emu) as c:
        st = c.rstats()
        assert not st.servo_on and not st.running and "PLAY" in st.flags
        with pytest.raises(Dx200Refused, match="2070"):
            c.start("AAA")                                 # servo off
        c.svon(True)
        assert c.rstats().servo_on
        with pytest.raises(Dx200Refused, match="not found"):
            c.start("NOSUCHJOB")
        with pytest.raises(Dx200Refused, match="SVON expects"):
            c.command("SVON", "7\r")
        assert c.rposj() == [0] * 8
        c.hold(True)
        assert c.rstats().hold
        with pytest.raises(Dx200Refused, match="hold"):
            c.start("AAA")
        c.hold(False)
        assert c.reset() == "0000" and c.cancel() == "0000"
        with pytest.raises(Dx200Refused, match="unknown"):
            c.command("FLY")
        assert c.rstats().servo_on                          # still connected and answering


def test_upload_validates_before_sending_and_runs(emu):
    c = _client(emu)
    assert c.upload_job(FIX / "AAA.JBI") == "AAA.JBI"
    assert c.list_jobs() == ["AAA.JBI"]
    assert c.upload_job(FIX / "AAA.JBI") == "AAA.JBI"    # replace
    # invalid locally: nothing is sent
    bad = (FIX / "AAA.JBI").read_text().replace("VJ=1.0", "VJ=0.0")
    with pytest.raises(JobRejected, match="VJ=0.0"):
        c.upload_job("AAA", bad)
    assert emu.refused_uploads == 0
    # valid for the client (default bounds) but refused by the controller (V > 17 mm/s there)
    fast = (FIX / "R1-S1-NONCOORD.JBI").read_text().replace("V=11.0", "V=50.0")
    line = fast.splitlines().index("MOVL C00003 EC00003 V=50.0") + 1
    with pytest.raises(JobRejected, match=f"JOB REJECTED.*:{line}: .*V=50.0"):
        c.upload_job("R1-S1-NONCOORD.JBI", fast)
    assert emu.refused_uploads == 1 and c.list_jobs() == ["AAA.JBI"]
    with c:
        c.svon(True)
        c.start("AAA")
        st = c.wait_until(lambda s: not s.running, timeout_s=10)
        assert st.servo_on
        assert c.rposj() == [0] * 8                         # AAA goes to all-zero pulses
        c.delete("AAA")
        with pytest.raises(Dx200Refused, match="not found"):
            c.start("AAA")
    assert c.list_jobs() == []
    c.delete_job("AAA")                                     # not there: no error


def test_timeouts_and_connection_errors():
    # a server that accepts and never answers
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    try:
        c = Dx200Client("127.0.0.1", port, timeout_s=0.3)
        t0 = time.monotonic()
        with pytest.raises(Dx200Error, match="no reply"):
            c.connect()
        assert time.monotonic() - t0 < 2.0
    finally:
        srv.close()
    with pytest.raises(Dx200Error, match="cannot connect"):
        Dx200Client("127.0.0.1", port, timeout_s=0.3).connect()


def test_refused_connect_and_closed_connection():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    port = srv.getsockname()[1]

    def serve():
        for reply in (b"NG: not now\r\n", b""):
            conn, _ = srv.accept()
            conn.recv(100)
            if reply:
                conn.sendall(reply)
            conn.close()
    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        with pytest.raises(Dx200Refused, match="not now"):
            Dx200Client("127.0.0.1", port, timeout_s=2).connect()
        with pytest.raises(Dx200Error, match="closed"):
            Dx200Client("127.0.0.1", port, timeout_s=2).connect()
    finally:
        t.join(5)
        srv.close()
