"""DX200 client: the state packet (the C++ codec through arcloop.dx200.state) read and written word for
word; commands, refusals, timeouts and uploads against the emulator (127.0.0.1, free ports)."""
from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest

from arcloop.dx200 import state as dx_state
from arcloop.dx200.client import Dx200Client, Dx200Error, Dx200Refused, JobRejected, StateReceiver
from arcloop.dx200.state import Dx200State
from arcloop.inform import ValidationConfig
from arcloop.twin.dx200.emulator import Dx200Emulator
from conftest import FIXTURES

# pyftpdlib (the emulator's FTP server) imports asyncore/asynchat, deprecated in 3.11
pytestmark = pytest.mark.filterwarnings("ignore:The (asyncore|asynchat) module is deprecated:DeprecationWarning")
FIX = FIXTURES / "inform"
#: the packet's words by field, as docs/dx200.md lays them out (the test's own reference)
WORDS = {"robot1_pulses": (2, 8), "robot2_pulses": (8, 14), "station_pulses": (14, 16),
         "robot1_deg_e4": (20, 26), "robot2_deg_e4": (26, 32), "station_deg_e4": (32, 34)}


# ---- the packet ---------------------------------------------------------------------------------------
def _random_packets(n: int, seed: int = 7) -> list[bytes]:
    rng = np.random.default_rng(seed)
    return [rng.integers(-2**31, 2**31, size=34, dtype=np.int64).astype("<i4").tobytes() for _ in range(n)]


def test_decode_reads_every_field_from_its_word_and_encode_gives_the_bytes_back():
    assert dx_state.STATE_BYTES == 136
    for data in _random_packets(100):
        s = dx_state.decode(data)
        words = struct.unpack("<34i", data)
        assert s.clock == words[0] and s.reserved1 == words[1] and s.reserved17 == words[17]
        assert s.flags == words[16] & 0xFFFFFFFF
        assert s.job_line == words[18] and s.job_step == words[19]
        for name, (a, b) in WORDS.items():
            assert list(getattr(s, name)) == list(words[a:b]), name
        assert np.allclose(s.robot1_rad(), np.radians(np.array(words[20:26]) / 1e4), rtol=1e-14, atol=1e-15)
        assert np.allclose(s.station_rad(), np.radians(np.array(words[32:34]) / 1e4), rtol=1e-14, atol=1e-15)
        assert dx_state.encode(s) == data


def test_a_state_built_field_by_field_encodes_into_its_words():
    s = Dx200State(clock=123456, robot1_pulses=np.array([1, -2, 3, -4, 5, -6]), station_pulses=np.array([-7, 8]),
                   flags=dx_state.FLAG_RUNNING | dx_state.FLAG_SERVO_ON, job_line=17, job_step=15,
                   robot1_deg_e4=np.array([900000, 0, 0, 0, 0, -1]), station_deg_e4=np.array([1, 2]))
    words = struct.unpack("<34i", dx_state.encode(s))
    assert words[0] == 123456 and words[2:8] == (1, -2, 3, -4, 5, -6) and words[14:16] == (-7, 8)
    assert words[16] == 0x808 and words[18:20] == (17, 15)
    assert words[20:26] == (900000, 0, 0, 0, 0, -1) and words[32:34] == (1, 2)
    assert sum(abs(w) for w in words[8:14] + words[26:32]) == 0 and words[1] == words[17] == 0
    assert s.running and s.servo_on and s.has(dx_state.FLAG_RUNNING) and not s.has(dx_state.FLAG_HOLD)
    assert s.flag_names() == ["RUNNING", "SERVO_ON"]
    assert s.robot1_rad()[0] == pytest.approx(np.pi / 2, abs=1e-12)
    s.flags = 0x80000000 | dx_state.FLAG_HOLD           # the top bit survives both ways
    assert dx_state.decode(dx_state.encode(s)).flags == s.flags
    assert not dx_state.decode(dx_state.encode(s)).running


def test_flag_names_are_the_bits_of_word_16():
    assert dx_state.FLAG_NAMES[0x01] == "STEP" and dx_state.FLAG_NAMES[0x800] == "SERVO_ON"
    assert sorted(dx_state.FLAG_NAMES) == [1 << b for b in range(12)]
    assert Dx200State(flags=0xFFF).flag_names() == list(dx_state.FLAGS)
    assert dx_state.deg_e4(np.radians([90.0, -0.00004, 0.00016, -1.23456])).tolist() == [900000, 0, 2, -12346]


def test_wrong_sizes_are_errors():
    for n in (0, 135, 137, 272):
        with pytest.raises(ValueError, match="136"):
            dx_state.decode(b"\0" * n)


def test_receiver_skips_bad_datagrams():
    with StateReceiver("127.0.0.1", 0) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        good = dx_state.encode(Dx200State(clock=42, job_line=3))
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
    # valid for the client (default bounds) but refused by the controller (a welding V > 17 mm/s there)
    fast = (FIX / "R1-S1-NONCOORD.JBI").read_text().replace(
        "MOVL C00003 EC00003 V=11.0", "ARCON ASF#(216)\nMOVL C00003 EC00003 V=50.0\nARCOF")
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


def test_a_layers_jobs_upload_over_one_login_and_none_if_one_is_invalid(emu):
    """upload_jobs validates every file before it sends any, then sends them over one FTP session."""
    c = _client(emu)
    good = (FIX / "AAA.JBI").read_text()
    other = good.replace("//NAME AAA", "//NAME BBB")
    bad = good.replace("//NAME AAA", "//NAME CCC").replace("VJ=1.0", "VJ=0.0")
    with pytest.raises(JobRejected, match="CCC.JBI.*VJ=0.0"):
        c.upload_jobs({"AAA.JBI": good, "BBB": other, "CCC.JBI": bad})
    assert c.list_jobs() == [] and emu.refused_uploads == 0          # the invalid third: nothing sent
    logins: list[int] = []
    real = c._ftp
    c._ftp = lambda: (logins.append(1), real())[1]
    assert c.upload_jobs({"AAA.JBI": good, "BBB": other}) == ["AAA.JBI", "BBB.JBI"] and len(logins) == 1
    assert sorted(c.list_jobs()) == ["AAA.JBI", "BBB.JBI"]
