#!/usr/bin/env python3
"""CPU seconds per process of one twin build: the supervisor, the daemon and the twin cell.

Runs ``arcloop build PART --cell twin --no-live --json ...`` and samples ``/proc/<pid>/stat`` (user +
system time) of the supervisor and of its children (the daemon ``arcloopd``, the twin ``arcloop twin``)
every ``--sample-s`` (0.25 s); a process's figure is its last sample before it exits (so up to that much
CPU at its end can be missed; the sampler itself costs CPU the build then does not have). Prints the build's JSON line figures (speed-up, RMS errors) and, per process, CPU
seconds and CPU seconds per controller second of arc-on + motion time.

    .venv/bin/python bench/build_cpu.py --layers 10 [--time-scale 100] [-- extra build args]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float | None:
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(f[11]) + int(f[12])) / TICK      # utime, stime (fields 14, 15)


def threads_cpu(pid: int) -> dict[int, tuple[str, float]]:
    """(name, CPU seconds) per thread id of ``pid``."""
    out: dict[int, tuple[str, float]] = {}
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return out
    for task in tasks:
        try:
            raw = (task / "stat").read_text()
        except OSError:
            continue
        name = raw[raw.index("(") + 1:raw.rindex(")")]
        f = raw.rsplit(")", 1)[1].split()
        out[int(task.name)] = (name, (int(f[11]) + int(f[12])) / TICK)
    return out


def _twin_frames(db: Path) -> int | None:
    """Frames the twin's camera sent (its last status in the build store), None if not recorded."""
    import sqlite3

    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
            row = c.execute("SELECT value FROM meta WHERE key = 'twin_status'").fetchone()
        return int(json.loads(row[0])["frames_sent"]) if row else None
    except (sqlite3.Error, ValueError, TypeError, KeyError):
        return None


def children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            out += [int(c) for c in (task / "children").read_text().split()]
    except OSError:
        pass
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def role(cmd: str) -> str:
    if "arcloopd" in cmd:
        return "daemon"
    if " -m arcloop twin " in cmd:
        return "twin"
    return "?"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", default="config/parts/bent_tube_45_lab_seam.yaml")
    ap.add_argument("--layers", type=int, default=10, help="layers to build (0: all)")
    ap.add_argument("--time-scale", type=float, default=100.0)
    ap.add_argument("--out", type=Path, default=None, help="build folder (default: a temporary one)")
    ap.add_argument("--threads", action="store_true", help="also CPU seconds per thread name (the 8 largest)")
    ap.add_argument("--sample-s", type=float, default=0.25,
                    help="seconds between two samples of /proc (default 0.25; every 0.05 s, with every thread's "
                         "stat read, the sampler took enough of the 2 cores to slow a 20-layer build from ~31x "
                         "to ~20x)")
    ap.add_argument("extra", nargs="*", help="more arguments for arcloop build (after --)")
    a = ap.parse_args()
    tmp = None
    out = a.out
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="arcloop-build-cpu-")
        out = Path(tmp.name) / "build"
    cmd = [sys.executable, "-m", "arcloop", "build", a.part, "--model", "hot", "--cell", "twin", "--no-live",
           "--json", "--out", str(out), "--time-scale", str(a.time_scale)]
    if a.layers:
        cmd += ["--layers", str(a.layers)]
    cmd += a.extra
    t0 = time.monotonic()
    sup = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, text=True)
    last: dict[int, tuple[str, float]] = {}
    per_thread: dict[int, dict[int, tuple[str, float]]] = {}   # pid -> tid -> last (name, CPU s)
    # the supervisor's CPU while the twin runs (the layer loop): from the twin's start to its end,
    # without the planning, keys and daemon start before it and the report's plots after it
    sup_at_twin: list[float] = []
    while sup.poll() is None:
        kids = children(sup.pid)
        twin_up = any(last.get(k, ("",))[0] == "twin" for k in kids)
        if twin_up and len(sup_at_twin) == 0 or (not twin_up and len(sup_at_twin) == 1 and last.get(sup.pid)):
            c = cpu_s(sup.pid)
            if c is not None:
                sup_at_twin.append(c)
        for pid in [sup.pid] + kids:
            c = cpu_s(pid)
            if c is not None:
                # the role from the command line once the child has exec'd (before, it is the supervisor's)
                known = pid in last and last[pid][0] in ("daemon", "twin", "supervisor")
                name = last[pid][0] if known else (role(cmdline(pid)) if pid != sup.pid else "supervisor")
                last[pid] = (name, c)
                if a.threads:
                    per_thread.setdefault(pid, {}).update(threads_cpu(pid))
        time.sleep(a.sample_s)
    wall = time.monotonic() - t0
    lines = [ln for ln in sup.stdout.read().splitlines() if ln.startswith("{")]
    res = json.loads(lines[-1]) if lines else {}
    rep = {}
    try:
        rep = json.loads((out / "report.json").read_text())
    except OSError:
        pass
    sim = rep.get("controller_time_s")
    if sim is None:   # a report from before issue 15's figures: the store has the controller time
        import sqlite3

        try:
            with sqlite3.connect(f"file:{out / 'build.sqlite'}?mode=ro", uri=True) as db:
                row = db.execute("SELECT value FROM meta WHERE key = 'sim_s'").fetchone()
            sim = float(json.loads(row[0])) if row else None
        except (sqlite3.Error, ValueError, TypeError):
            sim = None
    loop_wall = rep.get("wall_s")   # the layer loop's wall time (what the speed-up divides by)
    frames = _twin_frames(out / "build.sqlite") if a.threads else None
    print(f"build: rc {sup.returncode}, {res.get('layers')} layers, wall {wall:.1f} s, speed-up "
          f"{res.get('speedup_over_real_time')}, final {res.get('final_rmse_mm')} mm, max {res.get('max_rmse_mm')} mm")
    total = 0.0
    for pid, (name, c) in sorted(last.items(), key=lambda kv: kv[1][0]):
        total += c
        per = f", {c / sim * 1000:.1f} ms per controller s" if sim else ""
        print(f"  {name:10s} pid {pid}: {c:7.2f} CPU s{per}")
        if a.threads:
            names: dict[str, float] = {}
            for tn, tc in per_thread.get(pid, {}).values():
                names[tn] = names.get(tn, 0.0) + tc
            for tn, tc in sorted(names.items(), key=lambda kv: -kv[1])[:8]:
                print(f"      {tn:18s} {tc:7.2f} CPU s")
            # the busiest single thread (the twin's: its emulator clock, the serial path of every frame)
            if per_thread.get(pid):
                tn, tc = max(per_thread[pid].values(), key=lambda x: x[1])
                share = f", {100 * tc / loop_wall:.0f} % of the {loop_wall:.1f} s layer loop" if loop_wall else ""
                each = f", {tc / frames * 1e3:.2f} ms per frame of the {frames}" if frames and name == "twin" else ""
                print(f"      busiest thread ({tn}): {tc:.2f} CPU s{share}{each}")
    print(f"  {'total':10s}          {total:7.2f} CPU s over {wall:.1f} s wall ({total / wall:.2f} cores)")
    if len(sup_at_twin) == 2:
        loop = sup_at_twin[1] - sup_at_twin[0]
        per = f", {loop / sim * 1000:.1f} ms per controller s" if sim else ""
        print(f"  supervisor while the twin ran (the layer loop): {loop:.2f} CPU s{per}")
    if tmp is not None:
        tmp.cleanup()
    return sup.returncode


if __name__ == "__main__":
    sys.exit(main())
