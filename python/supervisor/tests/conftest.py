"""Shared fixtures: a loopback cell config on a free port and a Zenoh client session.

Every session and process a test opens is closed or stopped by its fixture.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from arcloop.util.netutil import free_tcp_port

REPO = Path(__file__).resolve().parents[3]
SHARED_DATA = REPO.parent / "shared" / "data"
#: the test fixtures, one copy for C++ and Python (fixtures/README.md names their sources)
FIXTURES = Path(__file__).resolve().parents[3] / "fixtures"


@pytest.fixture
def cell_files(tmp_path: Path) -> dict:
    """A daemon config listening on a free loopback port (mutual TLS, keys made for the test in
    tmp_path/keys) and a matching client config."""
    from arcloop.bus.certs import make_cell_keys

    port = free_tcp_port()
    cell = f"test{port}"
    keys = make_cell_keys(tmp_path / "keys", cell=cell)
    tls = {"ca_certificate": "keys/ca.pem", "certificate": "keys/{identity}.pem", "private_key": "keys/{identity}.key"}
    daemon = {"cell": cell, "zenoh": {"mode": "peer", "listen": [f"tls/127.0.0.1:{port}"],
                                      "multicast_scouting": False, "tls": tls},
              "controller": {"state_host": "127.0.0.1", "state_port": 0}}
    client = {"cell": cell, "zenoh": {"mode": "peer", "connect": [f"tls/127.0.0.1:{port}"],
                                      "multicast_scouting": False, "tls": tls}}
    d = tmp_path / "daemon_cell.yaml"
    c = tmp_path / "client_cell.yaml"
    d.write_text(yaml.safe_dump(daemon))
    c.write_text(yaml.safe_dump(client))
    return {"cell": cell, "port": port, "daemon": d, "client": c, "keys": keys}


@pytest.fixture
def client_session(cell_files: dict):
    """A supervisor's session on the cell of ``cell_files`` (it may query and arm)."""
    from arcloop.bus.session import open_session
    from arcloop.config.cell import load_cell_config

    session = open_session(load_cell_config(cell_files["client"]), identity="supervisor")
    yield session
    session.close()


PART = REPO / "config" / "parts" / "bent_tube_45.yaml"


@pytest.fixture(scope="session")
def watched_build(tmp_path_factory):
    """One short closed-loop twin build (3 layers, time scale 100) served live on a free port, watched
    from its start to its end by a Foxglove WebSocket client: (build folder, what the client got, the
    build's stdout JSON). Its folder (build.sqlite, build.mcap) is shared by the live, MCAP, export and
    replay tests."""
    import json
    import subprocess
    import sys
    import threading

    from _foxglove_client import collect
    from _processes import wait_gone

    out = tmp_path_factory.mktemp("watched") / "build"
    port = free_tcp_port()
    proc = subprocess.Popen([sys.executable, "-m", "arcloop", "build", str(PART), "--cell", "twin", "--out", str(out),
                             "--layers", "3", "--time-scale", "30", "--live-port", str(port), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    result: dict = {}
    client = threading.Thread(target=lambda: result.update(
        got=collect(f"ws://127.0.0.1:{port}", until=lambda c: proc.poll() is not None, timeout_s=120)), daemon=True)
    client.start()
    try:
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        wait_gone(out)
    client.join(30)
    assert proc.returncode == 0, stderr[-3000:]
    return out, result["got"], json.loads(stdout.strip().splitlines()[-1]), stderr
