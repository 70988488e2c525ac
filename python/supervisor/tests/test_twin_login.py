"""The twin's controller is not anonymous (issue 14, item 3): its FTP login is the cell YAML's
controller.ftp_user / ftp_password, and its servers listen on controller.host only."""
from __future__ import annotations

import ftplib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from arcloop.config.cell import load_cell_config
from arcloop.config.process import load_process
from arcloop.dx200.client import Dx200Client
from arcloop.plan import planner
from arcloop.twin.cell import TwinCell, TwinSettings
from arcloop.twin.plant import default_plant_params

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def plan():
    return planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))


def _login(port: int, user: str, password: str) -> str:
    """The FTP server's answer to USER/PASS: 'ok' or the error's text."""
    ftp = ftplib.FTP()
    ftp.connect("127.0.0.1", port, timeout=5)
    try:
        ftp.login(user, password)
        return "ok"
    except ftplib.error_perm as e:
        return str(e)
    finally:
        try:
            ftp.quit()
        except (OSError, ftplib.Error):
            ftp.close()


def test_the_twin_ftp_takes_only_the_cell_yaml_login_on_its_address(plan):
    cfg = load_cell_config(REPO / "config/cell.yaml", override={"controller": {
        "ftp_user": "welder", "ftp_password": "s3cret-pass", "host": "127.0.0.1"}})
    cell = TwinCell(cfg, plan, default_plant_params(), None, None, TwinSettings(time_scale=100.0))
    cell.emu.start()
    try:
        ftp_port, cmd_port = cell.emu.ports["ftp_port"], cell.emu.ports["command_port"]
        assert _login(ftp_port, "welder", "s3cret-pass") == "ok"
        # pyftpdlib answers a failed login after 3 s (against guessing): the three are tried at once
        tries = [("welder", "wrong"), ("anonymous", "a@b"), ("ftp", "")]
        with ThreadPoolExecutor(len(tries)) as pool:
            answers = list(pool.map(lambda t: _login(ftp_port, *t), tries))
        assert all(a.startswith("530") for a in answers), answers
        # the servers are bound to controller.host only, not every interface
        assert cell.emu._ftp._server.socket.getsockname() == ("127.0.0.1", ftp_port)
        assert cell.emu._cmd._sock.getsockname() == ("127.0.0.1", cmd_port)
        # the supervisor's client logs in with the YAML's login
        c2 = Dx200Client("127.0.0.1", cmd_port, ftp_port, ftp_user="welder", ftp_password="s3cret-pass", timeout_s=3.0)
        c2.connect()
        try:
            assert isinstance(c2.list_jobs(), list)
        finally:
            c2.close()
    finally:
        cell.emu.stop()
