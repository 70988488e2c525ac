"""Every twin fault kind, end to end with the real processes (supervisor, daemon, twin cell over
Zenoh, FTP, port-80 commands and the UDP state stream on loopback): the fault fires once mid-layer,
the build pauses with exit 3 naming what happened, the robot is stopped (HOLD, servo off: a
``controller_stop`` event with the controller's replies), the layer is recorded as aborted (or not
started), and a resume finishes the part without the fault firing again, with no process left behind.
"""
from __future__ import annotations

import io
import json
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _processes import children_of as _children_of, wait_gone as _wait_gone

REPO = Path(__file__).resolve().parents[3]
PART = REPO / "config" / "parts" / "bent_tube_45.yaml"
LAYERS = 3
FAULT_LAYER = 1

#: The stream watch needs its timeout (0.5 s of wall time at least) to pass while half a layer still
#: runs: the stream faults run the twin at 8x (half a layer ~1.4 s), the others at 50x.
SLOW_KINDS = {"state-loss": "8", "camera-loss": "8"}

#: kind -> (what the pause says, the faulted layer's state after it, whether the robot was moving)
CASES = {
    "alarm": (r"alarm 4100", "aborted", True),
    "pendant-hold": (r"held from the pendant", "aborted", True),
    "estop": (r"servo power went off during the job", "aborted", True),
    "state-loss": (r"no joint states from the controller \(the state stream is lost\)", "aborted", True),
    "camera-loss": (r"no camera frames \(the camera is lost\)", "aborted", True),
    "ftp-refuse": (r"rejected", "job_written", False),
}


def _arcloop(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    # --json: the outcome as one JSON object; --live-port 0: the live view on a free port (never 8765)
    return subprocess.run([sys.executable, "-m", "arcloop", "build", *args, "--json", "--live-port", "0"],
                          capture_output=True, text=True,
                          timeout=timeout)


def _q(db: Path, sql: str, *args) -> list[tuple]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        return c.execute(sql, args).fetchall()


#: in `make test`: one fault of each path (a job verdict, the stream watch, the upload); the other three
#: kinds take the same paths and run in `make faults` (marker long)
QUICK = ("alarm", "camera-loss", "ftp-refuse")


@pytest.mark.parametrize("kind", [k if k in QUICK else pytest.param(k, marks=pytest.mark.long) for k in CASES])
def test_a_twin_fault_pauses_stops_the_robot_and_resumes_cleanly(tmp_path, kind):
    import re

    reason, state, moving = CASES[kind]
    out = tmp_path / "build"
    db = out / "build.sqlite"
    r = _arcloop(str(PART), "--cell", "twin", "--out", str(out), "--layers", str(LAYERS),
                 "--time-scale", SLOW_KINDS.get(kind, "50"),
                 "--twin-fault", f"{kind}@{FAULT_LAYER}")
    assert r.returncode == 3, r.stderr[-3000:]
    assert re.search(reason, r.stderr), r.stderr[-3000:]
    assert f"layer {FAULT_LAYER}" in r.stderr
    states = [s for (s,) in _q(db, "SELECT state FROM layers ORDER BY layer")]
    assert states == ["complete"] * FAULT_LAYER + [state] + ["planned"] * (LAYERS - FAULT_LAYER - 1), states
    stops = [(layer, json.loads(d)) for layer, d in _q(db, "SELECT layer, data FROM events WHERE kind = "
                                                           "'controller_stop'")]
    assert len(stops) == 1 and stops[0][0] == FAULT_LAYER, stops
    stop = stops[0][1]
    assert [c["command"] for c in stop["commands"]] == ["HOLD 1", "SVON 0", "RSTATS"], stop
    assert stop["confirmed"] is True, stop
    if moving:   # the job was seen running when the fault hit it (and the stop came within one poll)
        assert stop["verdict"]["saw_running"] is True and not stop["verdict"]["ok"], stop
    fired = json.loads((out / "run" / "twin_faults_fired.json").read_text())
    assert [(f["kind"], f["layer"]) for f in fired] == [(kind, FAULT_LAYER)]
    assert not _wait_gone(out), _children_of(out)

    r2 = _arcloop("--resume", str(out))
    assert r2.returncode == 0, r2.stderr[-3000:]
    states = [s for (s,) in _q(db, "SELECT state FROM layers ORDER BY layer")]
    assert states == ["complete"] * LAYERS
    attempts = [a for (a,) in _q(db, "SELECT attempts FROM layers ORDER BY layer")]
    assert attempts == [1] * FAULT_LAYER + [2 if state == "aborted" else 1] + [1] * (LAYERS - FAULT_LAYER - 1)
    fired = json.loads((out / "run" / "twin_faults_fired.json").read_text())
    assert len(fired) == 1   # the resume did not repeat it
    # The twin's part: every layer deposited once, the aborted one twice (its partial attempt and the re-weld).
    (state_blob,) = _q(db, "SELECT state FROM twin_state ORDER BY layer DESC LIMIT 1")[0]
    with np.load(io.BytesIO(state_blob)) as z:
        deposited = int(z["history"].shape[0])
    assert deposited == LAYERS + (1 if state == "aborted" else 0), deposited
    assert not _wait_gone(out), _children_of(out)
