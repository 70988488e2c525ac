#!/usr/bin/env python3
"""`make faults`: kill each process of a twin build with SIGKILL at a random layer, then resume until the
build completes, and count what a kill may cost: layers lost (never complete), layers built twice (a
layer complete before the kill welded again, or the twin's part holding a layer twice), orphan processes
(a daemon or twin outliving its supervisor), and resumes that did not end the build.

    .venv/bin/python tools/kill_trials.py [--trials 20] [--layers 6] [--victims supervisor,daemon,twin]
                                          [--out DIR] [--seed 1] [--time-scale 50]

Victims: the supervisor (`arcloop build`: the resume must carry on), the daemon (`arcloopd`) and the
twin (`arcloop twin run`): their supervisor must pause the build (exit 3, the robot stopped) and the
resume must finish it. One JSON line per trial on stdout and `DIR/kill_trials.json` with the totals;
exit 1 when any trial lost or repeated a layer or left an orphan. Everything on 127.0.0.1, free ports;
every process started is stopped. Figures: docs/reliability.md.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PART = REPO / "config" / "parts" / "bent_tube_45_lab_seam.yaml"


def processes_of(out: Path) -> dict[str, int]:
    """pid of the daemon and the twin started for this build folder (by their command lines)."""
    r = subprocess.run(["pgrep", "-af", str(out)], capture_output=True, text=True)
    found: dict[str, int] = {}
    for line in r.stdout.splitlines():
        pid, _, cmd = line.partition(" ")
        if "pgrep" in cmd:
            continue
        if "arcloopd" in cmd:
            found["daemon"] = int(pid)
        elif " twin " in cmd and " run " in cmd:
            found["twin"] = int(pid)
    return found


def wait_gone(out: Path, timeout_s: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    left = list(processes_of(out).values())
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = list(processes_of(out).values())
    return left


def complete_layers(db: Path) -> dict[int, int]:
    """layer -> attempts, of the layers complete now."""
    if not db.is_file():
        return {}
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as c:
            return dict(c.execute("SELECT layer, attempts FROM layers WHERE state = 'complete'").fetchall())
    except sqlite3.Error:
        return {}


def twin_layers(db: Path) -> int | None:
    """Layers the twin's part holds (rows of its saved history), or None."""
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        row = c.execute("SELECT state FROM twin_state ORDER BY layer DESC LIMIT 1").fetchone()
    if row is None:
        return None
    with np.load(io.BytesIO(row[0])) as z:
        return int(z["history"].shape[0])


def build_cmd(out: Path, layers: int, time_scale: float, seed: int) -> list[str]:
    return [sys.executable, "-m", "arcloop", "build", str(PART), "--model", "hot", "--cell", "twin", "--out", str(out),
            "--layers", str(layers), "--time-scale", str(time_scale), "--seed", str(seed), "--no-live", "--json"]


def resume_cmd(out: Path) -> list[str]:
    return [sys.executable, "-m", "arcloop", "build", "--resume", str(out), "--no-live", "--json"]


def trial(victim: str, out: Path, layers: int, time_scale: float, seed: int, rng: random.Random) -> dict:
    db = out / "build.sqlite"
    kill_after = rng.randint(1, layers - 2)        # complete layers before the kill
    rec: dict = {"victim": victim, "kill_after_layer": kill_after, "seed": seed}
    proc = subprocess.Popen(build_cmd(out, layers, time_scale, seed), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.monotonic()
    killed = False
    try:
        while time.monotonic() - t0 < 300 and proc.poll() is None:
            done = complete_layers(db)
            if len(done) >= kill_after:
                # a moment into the next layer, so the kill lands mid-job as often as between jobs
                time.sleep(rng.uniform(0.0, 1.0))
                pid = proc.pid if victim == "supervisor" else processes_of(out).get(victim)
                if pid is not None:
                    os.kill(pid, signal.SIGKILL)
                    killed = True
                break
            time.sleep(0.05)
        rc = proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    rec["killed"] = killed
    rec["first_exit"] = rc
    before = complete_layers(db)
    rec["complete_before_resume"] = len(before)
    rec["orphans_after_kill"] = len(wait_gone(out))
    resumes = 0
    final_rc = rc
    while len(complete_layers(db)) < layers and resumes < 3:
        r = subprocess.run(resume_cmd(out), capture_output=True, text=True, timeout=600)
        resumes += 1
        final_rc = r.returncode
        rec.setdefault("resume_exits", []).append(r.returncode)
        if r.returncode not in (0, 3):
            rec["resume_error"] = r.stderr.strip().splitlines()[-1:] if r.stderr.strip() else []
    after = complete_layers(db)
    rec["resumes"] = resumes
    rec["final_exit"] = final_rc
    rec["lost_layers"] = [i for i in range(layers) if i not in after]
    # a layer complete before the kill welded again (its attempts grew), or the twin's part holding more
    rec["repeated_layers"] = [i for i, n in before.items() if after.get(i, n) != n]
    tl = twin_layers(db) if db.is_file() else None
    rec["twin_part_layers"] = tl
    if tl is not None and tl != len(after):
        rec["repeated_layers"].append(f"twin part holds {tl} layers for {len(after)} complete")
    rec["orphans_at_end"] = len(wait_gone(out))
    rec["wall_s"] = round(time.monotonic() - t0, 1)
    return rec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20, help="trials per victim (default 20)")
    ap.add_argument("--layers", type=int, default=6, help="layers of each build (default 6)")
    ap.add_argument("--victims", default="supervisor,daemon,twin", help="comma-separated (default all three)")
    ap.add_argument("--time-scale", type=float, default=50.0, help="the twin's time scale (default 50)")
    ap.add_argument("--seed", type=int, default=1, help="random seed of the kill points (default 1)")
    ap.add_argument("--out", default=None, help="where the builds and kill_trials.json go (default: a temp folder)")
    a = ap.parse_args(argv)
    if a.trials < 1 or a.layers < 3:
        ap.error("--trials >= 1 and --layers >= 3")
    victims = [v.strip() for v in a.victims.split(",") if v.strip()]
    bad = [v for v in victims if v not in ("supervisor", "daemon", "twin")]
    if bad:
        ap.error(f"--victims: unknown {bad} (supervisor, daemon, twin)")
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="arcloop-kill-trials-"))
    root.mkdir(parents=True, exist_ok=True)
    rng = random.Random(a.seed)
    results = []
    for victim in victims:
        for k in range(a.trials):
            out = root / f"{victim}-{k:02d}"
            rec = trial(victim, out, a.layers, a.time_scale, a.seed * 1000 + k, rng)
            results.append(rec)
            print(json.dumps(rec), flush=True)
    totals = {}
    for victim in victims:
        rs = [r for r in results if r["victim"] == victim]
        totals[victim] = {"trials": len(rs), "killed": sum(r["killed"] for r in rs),
                          "completed": sum(not r["lost_layers"] for r in rs),
                          "lost_layers": sum(len(r["lost_layers"]) for r in rs),
                          "repeated_layers": sum(len(r["repeated_layers"]) for r in rs),
                          "orphans": sum(r["orphans_after_kill"] + r["orphans_at_end"] for r in rs),
                          "resumes": sum(r["resumes"] for r in rs),
                          "first_exits": sorted({r["first_exit"] for r in rs}),
                          "median_wall_s": float(np.median([r["wall_s"] for r in rs]))}
    summary = {"layers": a.layers, "time_scale": a.time_scale, "seed": a.seed, "totals": totals}
    tmp = root / ".kill_trials.json.tmp"
    tmp.write_text(json.dumps({**summary, "trials": results}, indent=1))
    os.replace(tmp, root / "kill_trials.json")
    print(json.dumps(summary), flush=True)
    bad_trials = [r for r in results if r["lost_layers"] or r["repeated_layers"] or r["orphans_at_end"]
                  or r["orphans_after_kill"]]
    return 1 if bad_trials else 0


if __name__ == "__main__":
    raise SystemExit(main())
