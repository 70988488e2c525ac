"""The closed-loop build end to end, with the real processes: the supervisor (`arcloop build`),
the daemon (arcloopd), the twin cell (DX200 emulator + plant + IR camera), over real Zenoh and the
real DX200 protocols on loopback. A shortened part keeps it fast.

Checks are against independent reads: the SQLite store read with sqlite3, the twin's own part
state (how many layers it really deposited), report figures recomputed from the store.
"""
from __future__ import annotations

import io
import json
import os
import signal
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


def _build(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    # --json: the outcome as one JSON object; --live-port 0: the live view on a free port (never 8765)
    return subprocess.run([sys.executable, "-m", "arcloop", "build", *args, "--json", "--live-port", "0"],
                          capture_output=True, text=True,
                          timeout=timeout)


def _start_build(out: Path, layers: int, capture: bool) -> subprocess.Popen:
    """A closed-loop twin build of the first `layers` layers, running in the background."""
    pipe = subprocess.PIPE if capture else subprocess.DEVNULL
    return subprocess.Popen([sys.executable, "-m", "arcloop", "build", str(PART), "--cell", "twin", "--mode", "closed",
                             "--out", str(out), "--layers", str(layers), "--time-scale", "100", "--json",
                             "--live-port", "0"],
                            stdout=pipe, stderr=pipe, text=True)


def _wait_complete(db: Path, n: int, timeout_s: float = 120.0) -> int:
    """Waits (reading the store read-only, as any other process could) until n layers are complete."""
    deadline = time.monotonic() + timeout_s
    done = 0
    while time.monotonic() < deadline and done < n:
        time.sleep(0.2)
        if db.exists():
            try:
                with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
                    done = c.execute("SELECT COUNT(*) FROM layers WHERE state = 'complete'").fetchone()[0]
            except sqlite3.OperationalError:
                pass
    return done


def _layers(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as c:
        return c.execute("SELECT layer, state, attempts, v_cmd, solver FROM layers ORDER BY layer").fetchall()


def _twin_layers(db: Path) -> int:
    """Layers the twin's part really has (its deposition history in the last saved state)."""
    with sqlite3.connect(db) as c:
        state = c.execute("SELECT state FROM twin_state ORDER BY layer DESC LIMIT 1").fetchone()[0]
    with np.load(io.BytesIO(state)) as z:
        return int(z["history"].shape[0])


def test_closed_loop_build_against_the_twin(tmp_path):
    out = tmp_path / "build"
    r = _build(str(PART), "--cell", "twin", "--mode", "closed", "--model", "hot", "--out", str(out),
               "--layers", "5", "--time-scale", "100")
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "complete" and summary["layers"] == 5
    assert not _wait_gone(out), "daemon or twin still running after the build"

    db = out / "build.sqlite"
    rows = _layers(db)
    assert [row[0] for row in rows] == [0, 1, 2, 3, 4]
    assert all(row[1] == "complete" and row[2] == 1 for row in rows)
    # Layers after the base were corrected by the daemon's speed service, inside the bounds.
    for layer, _, _, v_cmd, solver in rows[1:]:
        info = json.loads(solver)
        assert info["source"] == "daemon speed service" and info["converged"] is True, (layer, info)
        v = np.array(json.loads(v_cmd), float)
        assert v.shape == (50,) and np.all((v >= 3.0) & (v <= 17.0))
    with sqlite3.connect(db) as c:
        per_layer = c.execute("SELECT layer, COUNT(*), SUM(height_mm IS NULL) FROM heights GROUP BY layer").fetchall()
        jobs = c.execute("SELECT COUNT(*) FROM events WHERE kind = 'job_sent'").fetchone()[0]
        errors = c.execute("SELECT layer, error_mm FROM heights ORDER BY layer, segment").fetchall()
        texts = c.execute("SELECT job_text FROM layers").fetchall()
    assert [(l, n) for l, n, _ in per_layer] == [(i, 50) for i in range(5)]
    assert all(missing <= 0.25 * 50 for _, _, missing in per_layer)
    assert jobs == 5
    assert all(t[0].startswith("/JOB\r\n") and t[0].rstrip().endswith("END") for t in texts)
    assert _twin_layers(db) == 5
    # The whole measurement chain (rendered frame -> flame -> kinematics -> ray vs torch axis ->
    # flattened height -> segment) against the twin's ground truth, the surface it deposited: what
    # is left is what the twin's camera chain makes of it (docs/twin.md, the camera chain), no bias.
    with sqlite3.connect(db) as c:
        state = c.execute("SELECT state FROM twin_state ORDER BY layer DESC LIMIT 1").fetchone()[0]
        measured = c.execute("SELECT layer, segment, height_mm FROM heights WHERE layer >= 1").fetchall()
    with np.load(io.BytesIO(state)) as z:
        truth = z["history"]
    d = np.array([h - truth[layer, seg] for layer, seg, h in measured if h is not None])
    assert d.size >= 150
    assert abs(d.mean()) < 0.3 and d.std() < 0.7, (d.mean(), d.std())

    report = json.loads((out / "report.json").read_text())
    assert report["planned_layers"] == 5 and report["jobs_sent"] == 5 and report["frames_processed"] > 500
    # The camera at the daemon's idle rate (camera.source.idle_fps, 1 Hz) while no layer is armed: the four
    # 60 s interpass waits are ~240 frames, not 7,200 (at 30 Hz throughout the twin would have sent about
    # 30 x the controller time); the daemon asked for its full rate at every layer and the twin followed.
    with sqlite3.connect(db) as c:
        twin_status = json.loads(c.execute("SELECT value FROM meta WHERE key = 'twin_status'").fetchone()[0])
    waits = 4 * 60.0
    assert twin_status["camera_rate_changes"] >= 2 * 4 and twin_status["camera_control_bad"] == 0
    assert twin_status["frames_sent"] < 30.0 * (report["controller_time_s"] - 0.9 * waits), twin_status
    assert report["wall_s"] > 0 and report["speedup_over_real_time"] > 1
    # the speed-up counts the controller's arc-on and motion time only (no dwell, no time between jobs)
    assert 0 < report["motion_arc_time_s"] < report["controller_time_s"]
    assert report["speedup_over_real_time"] == pytest.approx(report["motion_arc_time_s"] / report["wall_s"], rel=1e-12)
    for entry in report["layers"]:
        e = np.array([x for l, x in errors if l == entry["index"] and x is not None])
        assert entry["rmse_mm"] == pytest.approx(float(np.sqrt(np.mean(e ** 2))), rel=1e-9)
        assert entry["max_abs_error_mm"] == pytest.approx(float(np.max(np.abs(e))), rel=1e-9)
    assert report["final_rmse_mm"] == report["layers"][-1]["rmse_mm"]
    # The truth next to it: the plant's surface after the last layer against the plan, in the report and in
    # the build's JSON line.
    with sqlite3.connect(db) as c:
        h_d_last = np.array(json.loads(c.execute("SELECT h_d FROM plan_layers WHERE layer = 4").fetchone()[0]))
    true_last = float(np.sqrt(np.mean((truth[-1] - h_d_last) ** 2)))
    assert report["true_final_rmse_mm"] == pytest.approx(true_last, rel=1e-9)
    assert summary["true_final_rmse_mm"] == report["true_final_rmse_mm"]
    assert summary["true_max_rmse_mm"] == report["true_max_rmse_mm"] >= report["true_final_rmse_mm"]
    # The closed loop holds the error near the model error (the real CH run: ~0.6 mm).
    assert report["max_rmse_mm"] < 2.0
    for png in ("rmse_per_layer.png", "error_map.png", "speed_profiles.png", "shape.png"):
        assert (out / png).stat().st_size > 5000


@pytest.mark.long   # in `make faults`, beside tools/kill_trials.py's 20 kills of each process
def test_killed_supervisor_resumes_and_every_layer_is_built_once(tmp_path):
    out = tmp_path / "build"
    db = out / "build.sqlite"
    proc = _start_build(out, 7, capture=False)
    try:
        done = _wait_complete(db, 3)
        assert done >= 3, "the build did not get to layer 3"
        proc.send_signal(signal.SIGKILL)  # no chance to clean up
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not _wait_gone(out), "the daemon or twin outlived the killed supervisor"
    with sqlite3.connect(db) as c:
        before = dict(c.execute("SELECT layer, state FROM layers").fetchall())
    assert 3 <= sum(s == "complete" for s in before.values()) < 7

    r = _build("--resume", str(out))
    assert r.returncode == 0, (r.returncode, r.stdout[-1000:], r.stderr[-3000:])
    assert not _wait_gone(out)
    rows = _layers(db)
    assert [row[0] for row in rows] == list(range(7)) and all(row[1] == "complete" for row in rows)
    with sqlite3.connect(db) as c:
        heights = c.execute("SELECT layer, COUNT(*) FROM heights GROUP BY layer").fetchall()
        resumed = c.execute("SELECT COUNT(*) FROM events WHERE kind = 'resume'").fetchone()[0]
    assert heights == [(i, 50) for i in range(7)]
    assert resumed == 1
    # A layer complete before the kill was never welded again; the twin's part holds each layer once.
    for layer, state in before.items():
        if state == "complete":
            assert rows[layer][2] == 1, f"layer {layer} was started again"
    assert _twin_layers(db) == 7


def test_refuses_a_second_build_in_the_same_folder_and_bad_arguments(tmp_path):
    out = tmp_path / "b"
    out.mkdir()
    (out / "build.sqlite").write_bytes(b"")
    r = _build(str(PART), "--out", str(out))
    assert r.returncode == 2 and "holds a build already (continue it with --resume)" in r.stderr
    r = _build("--resume", str(tmp_path / "nothing"))
    assert r.returncode == 2 and "no build store" in r.stderr
    r = _build(str(PART))
    assert r.returncode == 2


def test_build_pauses_when_the_daemon_dies(tmp_path):
    out = tmp_path / "build"
    db = out / "build.sqlite"
    proc = _start_build(out, 12, capture=True)
    try:
        done = _wait_complete(db, 2)
        daemons = [ln.split()[0] for ln in _children_of(out) if "arcloopd" in ln]
        assert len(daemons) == 1, _children_of(out)
        os.kill(int(daemons[0]), signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, err[-2000:]
    assert "paused" in err
    with sqlite3.connect(db) as c:
        pauses = [m for (m,) in c.execute("SELECT message FROM events WHERE kind = 'pause'")]
        states = [s for (s,) in c.execute("SELECT state FROM layers ORDER BY layer")]
    assert pauses and any("daemon" in m or "no height" in m for m in pauses), pauses
    # Nothing was started after the pause: complete layers, then at most the one in flight
    # (job_written: nothing sent; started or welded: no heights recorded), then planned ones.
    n_done = states.count("complete")
    assert n_done >= 2 and states[:n_done] == ["complete"] * n_done, states
    rest = states[n_done:]
    assert all(s == "planned" for s in rest[1:]) and rest[0] in ("planned", "job_written", "aborted", "welded"), states
    with sqlite3.connect(db) as c:   # the robot was stopped on the way out, whatever the layer was doing
        stops = [json.loads(d) for (d,) in c.execute("SELECT data FROM events WHERE kind = 'controller_stop'")]
    assert stops and [x["command"] for x in stops[-1]["commands"]][:2] == ["HOLD 1", "SVON 0"], stops
    with sqlite3.connect(db) as c:
        assert c.execute("SELECT COUNT(*) FROM heights WHERE layer >= ?", (n_done,)).fetchone()[0] == 0
    assert not _wait_gone(out)


def test_ctrl_c_stops_at_a_layer_boundary_with_everything_saved(tmp_path):
    out = tmp_path / "build"
    db = out / "build.sqlite"
    proc = _start_build(out, 30, capture=True)
    try:
        done = _wait_complete(db, 2)
        proc.send_signal(signal.SIGINT)
        stdout, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-2000:]
    assert json.loads(stdout.strip().splitlines()[-1])["outcome"] == "stopped"
    assert "stopping after this layer" in err
    states = [s for (_, s, *_) in _layers(db)]
    n_done = states.count("complete")
    assert 2 <= n_done < 30 and states == ["complete"] * n_done + ["planned"] * (30 - n_done), states
    assert (out / "report.json").exists()
    assert not _wait_gone(out)


def test_ir_interpass_rule_waits_on_the_controller_until_the_part_cools(tmp_path):
    """The IR rule through the real processes: wait jobs (TIMER) run on the twin's controller while the
    daemon's reading of the part falls; the layer starts once it is below the threshold."""
    import yaml

    proc = yaml.safe_load((REPO / "config" / "process" / "er4043_160ipm_hot.yaml").read_text())
    proc["sequence"] = {"interpass": {"rule": "ir", "ir_threshold_counts": 7775.0, "ir_check_s": 10.0,
                                      "ir_max_wait_s": 600.0}}
    (tmp_path / "proc.yaml").write_text(yaml.safe_dump(proc))
    out = tmp_path / "build"
    # the IR rule alone (--interpass-wait 0: no arcloop wait before it)
    r = _build(str(PART), "--cell", "twin", "--out", str(out), "--layers", "3", "--model", str(tmp_path / "proc.yaml"),
               "--time-scale", "50", "--interpass-wait", "0")
    assert r.returncode == 0, r.stderr[-3000:]
    with sqlite3.connect(out / "build.sqlite") as c:
        waits = {layer: json.loads(d) for layer, d in c.execute("SELECT layer, data FROM events WHERE kind = 'interpass'")}
        wait_jobs = [m for (m,) in c.execute("SELECT message FROM events WHERE kind = 'job_verdict' AND message LIKE "
                                             "'interpass wait job %'")]
    assert sorted(waits) == [1, 2]                       # not before the first layer
    for w in waits.values():
        assert w["counts"] < 7775.0 and w["readings"][-1] == w["counts"]
        assert w["waited_s"] == 10.0 * (len(w["readings"]) - 1)
    assert sum(len(w["readings"]) - 1 for w in waits.values()) == len(wait_jobs)
    first = waits[1]
    assert first["readings"][0] > 7775.0 and first["waited_s"] >= 10.0    # the part was hot after the base
    assert all(m.endswith("ran to its END") for m in wait_jobs)
    assert not _wait_gone(out)


def test_dry_run_moves_and_watches_but_welds_nothing(tmp_path):
    out = tmp_path / "build"
    r = _build(str(PART), "--cell", "twin", "--out", str(out), "--layers", "3", "--dry-run", "--time-scale", "50")
    assert r.returncode == 0, r.stderr[-3000:]
    with sqlite3.connect(out / "build.sqlite") as c:
        states = [s for (s,) in c.execute("SELECT state FROM layers ORDER BY layer")]
        texts = [t for (t,) in c.execute("SELECT job_text FROM layers ORDER BY layer")]
        verdicts = [m for (m,) in c.execute("SELECT message FROM events WHERE kind = 'job_verdict'")]
        sent = [m for (m,) in c.execute("SELECT message FROM events WHERE kind = 'job_sent'")]
        status = json.loads(c.execute("SELECT value FROM meta WHERE key = 'twin_status'").fetchone()[0])
        calib = c.execute("SELECT COUNT(*) FROM events WHERE kind = 'calibration'").fetchone()[0]
    assert states == ["complete"] * 3
    assert all("ARCON" not in t and "ARCOF" not in t and "DRY RUN: arc off" in t for t in texts)
    # the camera robot moved before every layer, and every job ran to its END
    assert [m.split(":")[0] for m in verdicts] == [f"{w} job BENT_TUBE_45_{k}{i:03d}" for i in range(3)
                                                   for w, k in (("camera robot", "C"), ("dry-run", "L"))]
    assert all(m.endswith("ran to its END") for m in verdicts) and all("dry run" in m for m in sent)
    assert status["layers"] == 0 and calib == 0          # nothing deposited, nothing to calibrate
    assert not _wait_gone(out)
