"""`arcloop cell check` against the twin (everything holds) and against a controller with no daemon and a
controller that is not there (problems with their fixes, exit 1)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

from arcloop.util.netutil import free_tcp_port

REPO = Path(__file__).resolve().parents[3]


def _check(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arcloop", "cell", "check", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_cell_check_on_the_twin_finds_everything_a_build_needs():
    r = _check("--cell", "twin", "--json", "--seconds", "1")
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    rep = json.loads(r.stdout)
    assert rep["ok"] and rep["problems"] == []
    c, cam, d = rep["controller"], rep["camera"], rep["daemon"]
    assert c["reachable"] and c["protocol"] == "ethernet" and c["play"] and c["remote"] and c["tool"] == 0
    assert c["state_rate_hz"] > 100.0                        # the emulator streams 250 Hz of controller time, faster
    assert cam["fps"] > 0 and (cam["bit_depth"], cam["width"], cam["height"]) == (16, 320, 240)
    # the check's own limit: 0.5 s of wall lag, in controller seconds (the twin's controller runs faster)
    assert abs(cam["clock_offset_s"]) < 0.5 * max(1.0, c["state_rate_hz"] / 250.0)
    assert d["alive"] and d["clock"] == "controller"


def _cell_yaml(tmp_path: Path, command_port: int, ftp_port: int) -> Path:
    data = yaml.safe_load((REPO / "config" / "cell.yaml").read_text())
    data["controller"].update({"kind": "dx200", "command_port": command_port, "ftp_port": ftp_port,
                               "timeout_s": 1.0})
    data["zenoh"] = {"mode": "peer", "listen": [], "connect": [f"tcp/127.0.0.1:{free_tcp_port()}"],
                     "multicast_scouting": False, "allow_plain": True}   # no daemon here: no keys needed
    data["urdf"] = str(REPO / "urdf" / "cell.urdf")
    p = tmp_path / "cell.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_cell_check_names_a_missing_daemon_with_the_fix(tmp_path):
    emu = subprocess.Popen([sys.executable, "-m", "arcloop", "twin", "dx200", "--state-to", "none"],
                           stdout=subprocess.PIPE, text=True)
    try:
        ready = json.loads(emu.stdout.readline())
        r = _check("--cell", str(_cell_yaml(tmp_path, ready["command_port"], ready["ftp_port"])), "--json")
    finally:
        emu.terminate()
        emu.wait(10)
    assert r.returncode == 1, r.stderr[-2000:]
    rep = json.loads(r.stdout)
    assert rep["controller"]["reachable"] and not rep["daemon"]["alive"] and not rep["ok"]
    assert any(p["problem"].startswith("no daemon on arcloop/twin/") and "start arcloopd" in p["fix"]
               for p in rep["problems"]), rep["problems"]


def test_cell_check_on_a_controller_that_is_not_there(tmp_path):
    r = _check("--cell", str(_cell_yaml(tmp_path, free_tcp_port(), free_tcp_port())))
    assert r.returncode == 1
    assert "PROBLEM: the cell could not be opened: cannot connect to 127.0.0.1:" in r.stdout


def test_every_shipped_cell_yaml_validates():
    from arcloop.config.cell import load_cell_config

    shipped = sorted((REPO / "config" / "cells").glob("*.yaml"))
    assert shipped, "config/cells/ ships no cell YAML"
    for p in shipped:
        cfg = load_cell_config(p)
        assert cfg.controller.protocol in ("ethernet", "hses"), p
