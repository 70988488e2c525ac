"""The cell config schema (shared by the supervisor and the daemon) and the key builder."""
from __future__ import annotations

from pathlib import Path

import pytest

from arcloop.config import schema
from arcloop.bus.keys import Keys
from arcloop.config.cell import CellConfig, ConfigError, load_cell_config

REPO = Path(__file__).resolve().parents[3]


def test_repository_cell_config_is_valid():
    cfg = load_cell_config(REPO / "config" / "cell.yaml")
    assert cfg.cell == "twin"
    assert cfg.zenoh.multicast_scouting is False
    assert all(ep.startswith("tls/127.0.0.1:") for ep in cfg.zenoh.listen)   # mutual TLS by default
    assert cfg.zenoh.tls.certificate == str(REPO / "config" / "keys" / "{identity}.pem")


def test_defaults_then_file_then_override(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("cell: a\nzenoh:\n  mode: client\n  connect: ['tcp/127.0.0.1:1']\n  allow_plain: true\n")
    cfg = load_cell_config(f, override={"cell": "b"})
    assert cfg.cell == "b" and cfg.zenoh.mode == "client" and cfg.controller.command_port == 80


def test_errors_name_file_and_key(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("zenoh:\n  mode: client\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: zenoh\.connect"):
        load_cell_config(f)
    f.write_text("controller:\n  timeout_s: fast\n")
    with pytest.raises(ConfigError, match=r"controller\.timeout_s: expected a finite number, got 'fast'"):
        load_cell_config(f)


def test_digest_changes_with_content_only():
    a = schema.from_mapping(CellConfig, {"cell": "x"})
    b = schema.from_mapping(CellConfig, {"cell": "x", "zenoh": {"mode": "peer"}})
    c = schema.from_mapping(CellConfig, {"cell": "y"})
    assert schema.digest(a) == schema.digest(b) != schema.digest(c)


def test_schema_describes_every_key_with_a_description():
    rows = schema.describe(CellConfig)
    keys = {r[0] for r in rows}
    assert {"cell", "zenoh.mode", "zenoh.listen", "controller.state_port"} <= keys
    assert all(r[3] for r in rows), [r for r in rows if not r[3]]


def test_keys_are_the_cores_key_builder():
    """Python uses the C++ key builder itself (its texts are tested in cpp/tests/bus/keys_test.cpp);
    what Python relies on: a value type (equal, hashable, picklable) that round-trips heights keys."""
    import pickle

    from arcloop import core

    assert Keys is core.Keys
    k = Keys("cellA")
    assert k == Keys("cellA") and k != Keys("cellB") and len({k, Keys("cellA"), Keys("cellB")}) == 2
    assert pickle.loads(pickle.dumps(k)) == k and k.cell == "cellA"
    assert k.layer_of_heights_key(k.layer_heights(12)) == 12
    assert k.layer_of_heights_key(k.layer_heights_all) is None
    assert k.layer_of_heights_key(Keys("cellB").layer_heights(12)) is None
    with pytest.raises(ValueError, match="cell name"):
        Keys("bad/name")
