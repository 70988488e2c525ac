"""The twin as a stock cell (config/cells/twin_stock.yaml), end to end: the supervisor drives the DX200
emulator over HSES (commands and job files on UDP), the daemon polls the joint positions over HSES and
reads the frames from the twin's GigE Vision camera through its GenICam (Aravis) source -- the interfaces
of a stock DX200 and a FLIR A320, the real-cell code path. A short build and `cell check` through them."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from arcloop.loop.store import BuildStore

REPO = Path(__file__).resolve().parents[3]
STOCK = REPO / "config" / "cells" / "twin_stock.yaml"


def _have_gv_camera() -> bool:
    from arcloop.twin.gv_feed import gv_camera_executable

    try:
        gv_camera_executable()
        return True
    except FileNotFoundError:
        return False


pytestmark = pytest.mark.skipif(not _have_gv_camera(), reason="arcloop-gv-camera not built")


def _last_json(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])


def _logged_json(log: str, prefix: str) -> dict:
    m = re.search(re.escape(prefix) + r"(\{.*\})\s*$", log, re.MULTILINE)
    assert m, f"no '{prefix}' line in the daemon's log:\n{log[-3000:]}"
    return json.loads(m.group(1))


def test_a_stock_twin_builds_through_hses_and_gige_vision(tmp_path):
    # At time scale 5 the camera streams 150 frames/s over loopback UDP: a GigE Vision stream has no
    # back-pressure, and at 20x a loaded host loses frames in bursts (docs/results.md, the stock-cell path).
    out = tmp_path / "b"
    r = subprocess.run([sys.executable, "-m", "arcloop", "build", str(REPO / "config" / "parts" / "bent_tube_45.yaml"),
                        "--cell", "twin", "--config", str(STOCK), "--layers", "4", "--out", str(out),
                        "--live-port", "0", "--time-scale", "5", "--json",
                        "--interpass-wait", "0"],   # at 5x arcloop's 60 s wait would add 36 s of wall time
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    summary = _last_json(r.stdout)
    assert summary["outcome"] == "complete" and summary["layers"] == 4 and summary["jobs_sent"] == 4
    assert summary["final_rmse_mm"] < 1.0                          # the loop closed on these heights

    # The daemon was configured and ran as a stock cell's: HSES positions, the GenICam camera.
    cfg = yaml.safe_load((out / "run" / "daemon_cell.yaml").read_text())
    assert cfg["controller"]["protocol"] == "hses" and cfg["camera"]["source"]["kind"] == "genicam"
    log = (out / "run" / "arcloopd.log").read_text()
    assert "polling the DX200 state over HSES" in log and "camera source: genicam" in log
    cam = _logged_json(log, "camera Aravis Fake TWIN01 (127.0.0.1) at stop: ")
    assert cam["info"]["pixel_format"] == "Mono16" and cam["info"]["width"] == 320 and cam["info"]["height"] == 240
    assert cam["gaps"] == 0 and cam["wrong_format"] == 0 and cam["bad_image"] == 0
    meas = _logged_json(log, "measurement at stop: ")
    assert meas["clock"] == "host"                                 # HSES carries no controller clock
    # every frame the daemon measured came through the GenICam source (none by the twin's Zenoh path)
    assert meas["frames_in"] > 1000

    # Every layer verified as welded (its HSES job status seen running, then at its END) and measured.
    with BuildStore.open(out / "build.sqlite") as store:
        layers = list(store.layers())
        verdicts = store.events("job_verdict")
    assert [x.state for x in layers] == ["complete"] * 4, [x.state for x in layers]
    weld = [v for v in verdicts if v["message"].startswith("weld job")]
    assert len(weld) == 4 and all(v["data"]["ok"] and v["data"]["saw_running"] for v in weld)


def test_cell_check_commissions_the_stock_twin():
    r = subprocess.run([sys.executable, "-m", "arcloop", "cell", "check", "--cell", "twin", "--config", str(STOCK),
                        "--json", "--seconds", "1"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    rep = json.loads(r.stdout)
    assert rep["ok"] and rep["problems"] == []
    c, cam, d = rep["controller"], rep["camera"], rep["daemon"]
    assert c["reachable"] and c["protocol"] == "hses" and c["play"] and c["remote"]
    assert c["state_rate_hz"] > 100.0                              # the daemon's HSES poll
    assert cam["source"] == "genicam" and "TWIN01" in cam["device"] and cam["connected"]
    assert cam["pixel_format"] == "Mono16" and (cam["bit_depth"], cam["width"], cam["height"]) == (16, 320, 240)
    assert cam["fps"] > 0 and d["alive"] and d["clock"] == "host"
