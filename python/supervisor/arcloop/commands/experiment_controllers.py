"""``arcloop experiment controllers --out DIR``: the lab's controller against arcloop's (docs/control.md).

Each controller (``lab``, ``arcloop``) on each part (``bent_tube_45``, ``bent_tube_45_lab_seam``,
``bent_tube_90``) from each model start (``cold``, ``hot``), each seed. By default every case is
a real build, run as its own process: ``arcloop build PART --cell twin --controller C --model M
--seed S --no-live --json`` in ``DIR/<controller>/<part>_<model>_s<seed>/`` (``--jobs`` at a time, 2 by
default: the machine's cores); ``--in-process`` drives the real Sequencer against the plant instead
(seconds a case). ``--robustness`` adds, for both controllers on ``--robustness-part`` from the cold
model: the model's a and b 30 % off (a process YAML derived at run time), 30 % of the frames dropped
and the camera's clock 1 s off (twin options of issue 15; reported as not run on a twin without them).

Writes ``DIR/summary.json``: ``{controller: {"part:model[:variant]": {true_final_rmse_mm,
true_max_rmse_mm, final_rmse_mm, max_rmse_mm, standoff_events, completed_layers, planned_layers}}}``
(with several seeds: the median of each figure, the worst stand-off count and completed layers, and
the per-seed entries under "seeds"), ``DIR/goal.json`` (issue 16's goal per arcloop case) and
``DIR/controllers.png`` (per-layer true RMS error).

Exit codes: 0 every case ran (a paused build counts: its layers so far are in the table), 1 a case
failed, 2 bad input.
"""
from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("arcloop.experiments")


def _list(text: str, allowed: tuple[str, ...], what: str) -> list[str]:
    items = [x.strip() for x in text.split(",") if x.strip()]
    bad = [x for x in items if x not in allowed]
    if bad or not items:
        raise ValueError(f"--{what}: unknown {bad}, expected some of {list(allowed)}")
    return items


def _median_entry(entries: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    # the RMS figures always (None when no seed has one); the last-20-layer margins only for builds of 40
    # layers or more, as ControllerCase.summary writes them
    for k, always in (("true_final_rmse_mm", True), ("true_max_rmse_mm", True), ("final_rmse_mm", True),
                      ("max_rmse_mm", True), ("true_last20_median_mm", False),
                      ("true_share_over_goal_after_20", False)):
        vals = [e[k] for e in entries if e.get(k) is not None]
        if vals or always:
            out[k] = float(np.median(vals)) if vals else None
    out["standoff_events"] = max(e["standoff_events"] for e in entries)
    out["completed_layers"] = min(e["completed_layers"] for e in entries)
    out["planned_layers"] = max(e["planned_layers"] for e in entries)
    notes = [e["note"] for e in entries if e.get("note")]
    if notes:
        out["note"] = notes[0]
    if len(entries) > 1:
        out["seeds"] = entries
    return out


def _build_cmd(case: Any, out: Path, seed: int, time_scale: float, missing: float) -> list[str] | str:
    from arcloop.experiments.controllers import MODEL_SHARE, derived_process, part_file, twin_options_for

    twin, why = twin_options_for(case.variant, time_scale, seed)
    if twin is None:
        return str(why)
    model = (str(derived_process(case.model, out.parent / "_process", MODEL_SHARE[case.variant]))
             if case.variant in MODEL_SHARE else case.model)
    cmd = [sys.executable, "-m", "arcloop", "build", str(part_file(case.part)), "--cell", "twin", "--controller",
           case.controller, "--model", model, "--out", str(out), "--time-scale", f"{time_scale:g}", "--seed",
           str(seed), "--no-live", "--json", "--missing-fraction-max", f"{missing:g}"]
    if case.variant == "drop30":
        cmd += ["--twin-frame-drop", "0.3"]
    elif case.variant == "offset1s":
        cmd += ["--twin-camera-offset", "1.0"]
    return cmd


def _write(out: Path, results: list, seeds: list[int], partial: bool) -> tuple[dict, dict]:
    """summary.json, goal.json and the plot of ``results`` so far (atomically; ``partial``: no plot yet)."""
    from arcloop.experiments import controllers as X
    from arcloop.util.atomic import write_bytes

    summary: dict[str, dict[str, Any]] = {}
    grouped: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r, seed in results:
        grouped.setdefault((r.controller, r.key), []).append({**r.summary(), "seed": seed})
    for (c, key), entries in grouped.items():
        summary.setdefault(c, {})[key] = _median_entry(entries)
    goal = X.goal_check(summary)
    write_bytes(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    write_bytes(out / "goal.json", (json.dumps(goal, indent=2) + "\n").encode())
    if not partial:
        X.plot_cases([r for r, s in results if s == seeds[0]], out / "controllers.png")
    return summary, goal


def _paused_on_missing_heights(build: Path) -> bool:
    try:
        pauses = json.loads((build / "report.json").read_text()).get("pauses") or []
    except (OSError, ValueError):
        return False
    return bool(pauses) and "have no height" in str(pauses[-1])


def run(args: argparse.Namespace) -> int:
    from arcloop.experiments import controllers as X
    from arcloop.util.atomic import write_bytes

    try:
        ctrls = _list(args.controllers, X.CONTROLLER_NAMES, "controllers")
        parts = _list(args.parts, X.PARTS, "parts")
        models = _list(args.models, X.MODELS, "models")
        seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
        if not seeds or any(not 0 <= s < 2 ** 32 for s in seeds):
            raise ValueError(f"--seeds: expected comma-separated seeds 0..{2**32 - 1}, got {args.seeds!r}")
        if args.robustness_part not in X.PARTS:
            raise ValueError(f"--robustness-part: expected one of {list(X.PARTS)}, got {args.robustness_part!r}")
        if args.resumes < 0:
            raise ValueError(f"--resumes: expected >= 0, got {args.resumes}")
        if args.jobs < 1:
            raise ValueError(f"--jobs: expected >= 1, got {args.jobs}")
        if args.time_scale <= 0:
            raise ValueError(f"--time-scale: expected > 0, got {args.time_scale}")
    except ValueError as e:
        print(f"arcloop experiment: error: {e}")
        return 2
    out = Path(args.out)
    if not args.in_process and (out / "summary.json").exists():
        print(f"arcloop experiment: error: {out} already holds an experiment (summary.json): choose a new --out")
        return 2
    # paired: the two controllers of a case run side by side (a cut-short experiment still compares them)
    cases = [X.ControllerCase(c, p, m) for p in parts for m in models for c in ctrls]
    if args.robustness:
        cases += [X.ControllerCase(c, args.robustness_part, "cold", v) for c in ctrls for v in X.VARIANTS]
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    results: list[tuple[X.ControllerCase, int]] = []
    if args.in_process:
        for case in cases:
            for seed in seeds:
                if case.variant in ("drop30", "offset1s"):
                    r = X.ControllerCase(case.controller, case.part, case.model, case.variant,
                                         note="not run in process (frames and clocks are the real loop's)")
                else:
                    r = X.run_inprocess_case(case.controller, case.part, case.model, seed=seed, layers=args.layers,
                                             variant=case.variant)
                results.append((r, seed))
    else:
        jobs: list[tuple[X.ControllerCase, int, Path]] = []
        for case in cases:
            for seed in seeds:
                name = f"{case.part}_{case.model}{'_' + case.variant if case.variant else ''}_s{seed}"
                jobs.append((case, seed, out / case.controller / name))
        taken = [str(d) for _, _, d in jobs if (d / "build.sqlite").exists()]
        if taken:
            print(f"arcloop experiment: error: {taken[0]} already holds a build: choose a new --out")
            return 2

        def one(job: tuple[X.ControllerCase, int, Path]) -> tuple[X.ControllerCase, int]:
            case, seed, d = job
            r = X.ControllerCase(case.controller, case.part, case.model, case.variant, out=str(d))
            cmd = _build_cmd(case, d, seed, args.time_scale, args.missing_fraction_max)
            if isinstance(cmd, str):
                r.note = cmd
                return r, seed
            if args.layers is not None:
                cmd += ["--layers", str(args.layers)]
            d.parent.mkdir(parents=True, exist_ok=True)
            log.info("%s %s seed %d: %s", case.controller, case.key, seed, " ".join(cmd))
            with open(d.parent / f"{d.name}.log", "wb") as logf:
                code = subprocess.run(cmd, stdout=logf, stderr=subprocess.STDOUT).returncode
                resumed = 0
                # A twin starved of CPU loses camera frames: a layer without heights pauses the build (as it
                # should). The operator's answer, resume, is what the experiment does (up to --resumes times);
                # the case's note says so. Any other pause (stand-off, a fault) stays a result.
                while code == 3 and resumed < args.resumes and _paused_on_missing_heights(d):
                    resumed += 1
                    code = subprocess.run([sys.executable, "-m", "arcloop", "build", "--resume", str(d), "--no-live",
                                           "--json"], stdout=logf, stderr=subprocess.STDOUT).returncode
            r = X.read_case(r, d, code)
            if resumed:
                r.note = f"resumed {resumed}x after layers without heights" + (f"; {r.note}" if r.note else "")
            return r, seed

        import threading

        lock = threading.Lock()

        def done(job: tuple[X.ControllerCase, int, Path]) -> tuple[X.ControllerCase, int]:
            r = one(job)
            with lock:   # the table so far after every case: an experiment cut short keeps what it measured
                results.append(r)
                _write(out, results, seeds, partial=True)
            return r

        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            list(pool.map(done, jobs))
    summary, goal = _write(out, results, seeds, partial=False)
    f = lambda x: f"{x:6.2f}" if x is not None else f"{'-':>6s}"  # noqa: E731
    print(f"{'controller':10s} {'case':36s} {'true fin':>8s} {'true max':>8s} {'meas fin':>8s} {'stand-off':>9s} "
          f"{'layers':>9s}  note")
    for c in ctrls:
        for key, s in summary.get(c, {}).items():
            met = "" if c != "arcloop" or key not in goal else ("goal met" if goal[key]["met"] else "goal NOT met")
            print(f"{c:10s} {key:36s} {f(s['true_final_rmse_mm']):>8s} {f(s['true_max_rmse_mm']):>8s} "
                  f"{f(s['final_rmse_mm']):>8s} {s['standoff_events']:9d} {s['completed_layers']:4d}/"
                  f"{s['planned_layers']:<4d}  {met} {s.get('note', '')}")
    print(f"wrote {out / 'summary.json'}, {out / 'goal.json'} and {out / 'controllers.png'} "
          f"({time.monotonic() - t0:.0f} s)")
    failed = any((r.note or "").startswith("failed") for r, _ in results)
    return 1 if failed else 0
