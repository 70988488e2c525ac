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
    """A daemon config listening on a free loopback port and a matching client config."""
    port = free_tcp_port()
    cell = f"test{port}"
    daemon = {"cell": cell, "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{port}"],
                                      "multicast_scouting": False},
              "controller": {"state_host": "127.0.0.1", "state_port": 0}}
    client = {"cell": cell, "zenoh": {"mode": "peer", "connect": [f"tcp/127.0.0.1:{port}"],
                                      "multicast_scouting": False}}
    d = tmp_path / "daemon_cell.yaml"
    c = tmp_path / "client_cell.yaml"
    d.write_text(yaml.safe_dump(daemon))
    c.write_text(yaml.safe_dump(client))
    return {"cell": cell, "port": port, "daemon": d, "client": c}


@pytest.fixture
def client_session(cell_files: dict):
    from arcloop.bus.session import open_session
    from arcloop.config.cell import load_cell_config

    session = open_session(load_cell_config(cell_files["client"]))
    yield session
    session.close()
