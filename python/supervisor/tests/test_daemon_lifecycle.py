"""The real daemon: liveliness token, status query, clean SIGTERM stop, bad configs."""
from __future__ import annotations

import json
import os
import signal
import sys
import subprocess
import time

import pytest

from arcloop.bus.keys import Keys
from arcloop.bus.session import get_json
from arcloop.daemon.process import DaemonProcess, wait_for_token
from arcloop.util.paths import daemon_executable
from arcloop.config import schema
from arcloop.config.cell import load_cell_config


def test_daemon_token_status_and_clean_stop_repeatedly(cell_files, client_session):
    # 5 starts in `make test` (1.8 s each); ARCLOOP_LIFECYCLE_RUNS=20 (or more) for a longer trial.
    keys = Keys(cell_files["cell"])
    expected_digest = schema.digest(load_cell_config(cell_files["daemon"]))
    for i in range(int(os.environ.get("ARCLOOP_LIFECYCLE_RUNS", "5"))):
        d = DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session).start()
        try:
            status = get_json(client_session, keys.daemon_status, timeout_s=5.0)
            assert len(status) == 1, f"run {i}: {status}"
            s = status[0]
            assert s["version"] == "0.1.0"
            assert s["cell"] == cell_files["cell"]
            assert s["pid"] == d.proc.pid
            assert 0.0 <= s["uptime_s"] < 30.0
            assert s["config_digest"] == expected_digest
            t0 = time.monotonic()
            d.proc.send_signal(signal.SIGTERM)
            rc = d.proc.wait(timeout=5)
            elapsed = time.monotonic() - t0
            assert rc == 0, f"run {i}: exit {rc}: {d.stderr_text}"
            assert elapsed < 2.0, f"run {i}: took {elapsed:.2f} s to stop"
            assert wait_for_token(client_session, keys.daemon_alive, False, 5.0), f"run {i}: token still alive"
        finally:
            d.kill()
            d.stop()


def test_daemon_answers_on_the_keys_of_the_builder(cell_files, client_session):
    """The daemon's layer and heights queryables sit on Keys' texts: an unknown layer's heights and a
    malformed layer spec are answered with errors that name them (not silence, not layer 0)."""
    keys = Keys(cell_files["cell"])
    with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session):
        with pytest.raises(RuntimeError, match="layer 7: no heights"):
            get_json(client_session, keys.layer_heights(7), timeout_s=5.0)
        with pytest.raises(RuntimeError, match="layer: not JSON"):
            get_json(client_session, keys.daemon_layer, payload=b"{nope", timeout_s=5.0)


def test_sigint_also_stops_cleanly(cell_files, client_session):
    with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session) as d:
        d.proc.send_signal(signal.SIGINT)
        assert d.proc.wait(timeout=5) == 0
    assert "stopping on" in d.stderr_text


def _run_daemon(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(daemon_executable()), *args], capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize("text,field", [
    ("cell: 'has space'\n", "cell"),
    ("zenoh:\n  mode: satellite\n", "zenoh.mode"),
    ("zenoh:\n  listen: [nonsense]\n", "zenoh.listen[0]"),
    ("zenoh:\n  multicast_scouting: maybe\n", "zenoh.multicast_scouting"),
    ("controller:\n  command_port: 70000\n", "controller.command_port"),
    ("zenoh:\n  lisen: []\n", "zenoh.lisen"),
    ("cell: [unclosed\n", "line"),
])
def test_bad_config_is_one_line_naming_file_and_field_exit_2(tmp_path, text, field):
    bad = tmp_path / "bad_cell.yaml"
    bad.write_text(text)
    r = _run_daemon("--config", str(bad))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert str(bad) in lines[0] and field in lines[0], lines[0]


def test_missing_config_file_and_bad_arguments(tmp_path):
    r = _run_daemon("--config", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "nope.yaml" in r.stderr
    assert _run_daemon().returncode == 2
    assert _run_daemon("--frobnicate").returncode == 2


def test_version_and_help():
    r = _run_daemon("--version")
    assert r.returncode == 0 and r.stdout.strip() == "arcloopd 0.1.0"
    r = _run_daemon("--help")
    assert r.returncode == 0 and "--config" in r.stdout


def test_status_cli_against_running_daemon(cell_files, client_session):
    with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session):
        r = subprocess.run([sys.executable, "-m", "arcloop", "status", "--config", str(cell_files["client"])], capture_output=True,
                           text=True, timeout=30)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert out["alive"] is True and out["cell"] == cell_files["cell"]
