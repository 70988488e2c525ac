"""The published study's four cases on the 45 degree tube, against the twin's plant.

OC / OH: open loop, nominal speeds from the cold / hot model. CC / CH: closed loop, each
layer's speeds solved from the previous layer's measured heights with the cold / hot model
(the control law of :mod:`arcloop.loop.control_law`, docs/process.md, control law).

Both ways to run a case drive the same :class:`arcloop.loop.sequencer.Sequencer`:

- :func:`run_case_build` (the default of ``arcloop experiment paper-cases``): the real loop, the
  same as ``arcloop build PART --cell twin --mode open|closed --model cold|hot``: the daemon
  arcloopd, the twin cell process (DX200 emulator, plant, IR camera) and the supervisor over
  Zenoh and the DX200 protocols, one build folder (build.sqlite, report.json) per case. Its
  figures are read back from the case's ``report.json``.
- :func:`run_case` (``--in-process``): the sequencer against in-process fakes of the controller
  and the daemon around the plant (:mod:`arcloop.experiments.inprocess`), an in-memory build
  store, the core optimizer: no processes, no camera (about a second per case; used by the twin's
  calibration and the fast tests).

The part is ``config/parts/bent_tube_45_lab_seam.yaml`` (:func:`default_part`): the demo tube
with the seam where the lab had it; its nominal plan comes from the project's planner.
"""
from __future__ import annotations

import functools
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from arcloop.experiments.inprocess import InProcessCell, TubeLayers, TubePlan
from arcloop.loop.sequencer import Sequencer
from arcloop.loop.settings import DEFAULT_BETA, LoopSettings
from arcloop.loop.store import BuildStore
from arcloop.twin.calibrate import INTERLAYER_S
from arcloop.twin.plant import COLD, HOT, Plant, PlantParams, default_plant_params

log = logging.getLogger("arcloop.experiments")

CASES = ("OC", "OH", "CC", "CH")
CASES_OF_RUN = {"OH": "OH", "CC": "CC", "CH": "CH", "OC": "OC"}
CASE_MODES = {"OC": ("open", "cold"), "OH": ("open", "hot"), "CC": ("closed", "cold"), "CH": ("closed", "hot")}


@functools.lru_cache(maxsize=4)
def _plan(part_file: str):
    from arcloop.config.part import load_part
    from arcloop.config.process import load_process
    from arcloop.plan.planner import plan_part
    from arcloop.util.paths import CONFIG_DIR

    part = load_part(part_file)
    process = load_process(CONFIG_DIR / "process" / "er4043_160ipm_hot.yaml")
    return plan_part(part, process, kinematics=False)


def default_part() -> Path:
    """The part of the study's four cases: the 45 degree tube with its path starting on the thin
    side, where the real builds had their arc start/stop seam (see the part file)."""
    from arcloop.util.paths import CONFIG_DIR

    return CONFIG_DIR / "parts" / "bent_tube_45_lab_seam.yaml"


def planned_tube(layers: int | None = None, part_file: str | Path | None = None) -> TubePlan:
    """The tube from the project's planner (no kinematics needed here), angled layers only."""
    plan = _plan(str(part_file or default_part()))
    angled = ~plan.is_base
    dh = plan.dh_nom[angled]
    if np.ptp(dh, axis=0).max() > 1e-9:
        raise ValueError("planned_tube: the layers' nominal increments differ; not a constant-angle tube")
    n_layers = int(angled.sum()) if layers is None else min(int(layers), int(angled.sum()))
    pts = plan.path_xy
    chord = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    return TubePlan(dh[0].copy(), chord, n_layers, float(plan.layer_angle_rad),
                    np.asarray(plan.directions[angled][:n_layers], int))


@dataclass
class CaseSettings:
    v_min_mm_s: float = 3.0          # the closed-loop bounds of the study
    v_max_mm_s: float = 17.0
    beta: float = DEFAULT_BETA
    interlayer_s: float = INTERLAYER_S


@dataclass
class CaseResult:
    case: str
    rmse_mm: np.ndarray            # per layer, from the measured heights (as the study reports)
    true_rmse_mm: np.ndarray       # per layer, from the plant's true heights
    max_abs_error_mm: np.ndarray
    speeds: np.ndarray             # (layers, segments) commanded
    measured_error_mm: np.ndarray  # (layers, segments)
    flagged_layers: list[int] = field(default_factory=list)
    solver_failures: int = 0

    def summary(self) -> dict:
        return {"max_rmse_mm": float(np.max(self.rmse_mm)), "final_rmse_mm": float(self.rmse_mm[-1]),
                "layers": int(self.rmse_mm.size)}


def run_case(case: str, layers: int = 105, params: PlantParams | None = None, seed: int = 0,
             plan: TubePlan | None = None, settings: CaseSettings | None = None) -> CaseResult:
    """Builds the tube with one of the four cases against a fresh plant, through the real sequencer."""
    if case not in CASES:
        raise ValueError(f"case: expected one of {CASES}, got {case!r}")
    params = params or default_plant_params()
    s = settings or CaseSettings()
    plan = plan or planned_tube(layers)
    layers = min(layers, plan.layers)
    mode, model_name = CASE_MODES[case]
    model = COLD if model_name == "cold" else HOT
    v_nom = model.speed(plan.dh_nom)
    if mode == "closed":
        v_nom = np.clip(v_nom, s.v_min_mm_s, s.v_max_mm_s)
    n = plan.n_segments
    cell = InProcessCell(Plant(params, n, plan.segment_length_mm, seed=seed), plan, s.interlayer_s)
    source = TubeLayers(plan, v_nom, layers)
    # every layer is recorded: a case never pauses (the open-loop cases run past the stand-off limit
    # as the real open-loop run did, and the plant's measurements have no missing segment)
    loop = LoopSettings(mode=mode, controller="lab", a=model.a, b=model.b, v_min_mm_s=s.v_min_mm_s,
                        v_max_mm_s=s.v_max_mm_s,
                        beta=s.beta, missing_fraction_max=1.0, pause_on_standoff=False)
    with BuildStore.in_memory({"mode": mode, "case": case}) as store:
        store.save_plan(np.array([plan.desired(i + 1) for i in range(layers)]), np.tile(plan.dh_nom, (layers, 1)),
                        np.tile(v_nom, (layers, 1)), np.array([plan.direction(i + 1) for i in range(layers)]))
        Sequencer(store, source, cell, cell, loop, cell.write_job, twin=cell).run()
        meas_err = np.array([store.heights(i)["error_mm"] for i in range(layers)])
        speeds = np.array([store.layer(i).v_cmd for i in range(layers)])
        failures = len(store.events("solver_fallback"))
    true_err = np.array([r.height_mm - plan.desired(i + 1) for i, r in enumerate(cell.results)])
    flagged = [i + 1 for i, r in enumerate(cell.results) if r.flagged]
    rmse = np.sqrt(np.mean(meas_err ** 2, axis=1))
    return CaseResult(case, rmse, np.sqrt(np.mean(true_err ** 2, axis=1)), np.max(np.abs(meas_err), axis=1),
                      speeds, meas_err, flagged, failures)


@dataclass
class BuildCaseResult:
    """One case run through ``arcloop build --cell twin``: its build folder and what its report says."""

    case: str
    out: Path                      # the case's build folder (build.sqlite, report.json, plan.npz, ...)
    exit_code: int                 # the build's: 0 done, 3 paused, other: failed
    report: dict | None            # report.json as written by the build (None if it wrote none)
    rmse_mm: np.ndarray            # per completed angled layer (base layers left out), first angled layer first
    base_layers: int = 0
    paused: str | None = None      # the pause's reason (e.g. the stand-off limit), None if not paused
    failed: str | None = None
    standoff_layers: list[int] = field(default_factory=list)   # layers past the stand-off limit, not paused on

    def summary(self) -> dict:
        """The case's entry of summary.json, taken from its report.json."""
        r = self.report or {}
        s: dict = {"max_rmse_mm": r.get("max_rmse_mm"), "final_rmse_mm": r.get("final_rmse_mm"),
                   "true_max_rmse_mm": r.get("true_max_rmse_mm"), "true_final_rmse_mm": r.get("true_final_rmse_mm"),
                   "layers": int(r.get("completed_layers", 0))}
        if self.paused is not None:
            s["paused"] = self.paused
        if self.failed is not None:
            s["failed"] = self.failed
        if self.standoff_layers:
            s["standoff_layers"] = len(self.standoff_layers)
        return s


def run_case_build(case: str, out: str | Path, part: str | Path | None = None, layers: int | None = None,
                   time_scale: float = 100.0, seed: int = 0, settings: CaseSettings | None = None,
                   pause_on_standoff: bool = True, missing_fraction_max: float = 0.25) -> BuildCaseResult:
    """Builds the part with one of the four cases through the real loop (``arcloop build --cell twin``).

    ``out`` must not hold a build yet. ``layers`` counts the build's layers as ``arcloop build
    --layers`` does (base layers included; None: the whole part). A pause (exit 3: the stand-off
    limit of an open-loop case, a missing daemon, ...) is a result, not an error: the layers welded
    so far are in the report and the reason in :attr:`BuildCaseResult.paused`. With
    ``pause_on_standoff=False`` a layer past the stand-off limit is recorded (a "standoff" event)
    and the build goes on, as the real open-loop run did (its weld oxidised).
    """
    from arcloop.live.session import LiveOptions
    from arcloop.loop.build import Build, BuildOptions
    from arcloop.loop.cells import TwinOptions
    from arcloop.loop.sequencer import Paused
    from arcloop.plan.plan import Plan

    if case not in CASES:
        raise ValueError(f"case: expected one of {CASES}, got {case!r}")
    out = Path(out)
    if (out / "build.sqlite").exists():
        raise ValueError(f"{out / 'build.sqlite'} exists: the case folder already holds a build (choose a new --out)")
    s = settings or CaseSettings()
    mode, model = CASE_MODES[case]
    opts = BuildOptions(part=str(part or default_part()), out=out, cell="twin", model=model, layers=layers,
                        loop={"mode": mode, "controller": "lab", "beta": s.beta, "v_min_mm_s": s.v_min_mm_s,
                              "v_max_mm_s": s.v_max_mm_s,
                              "pause_on_standoff": pause_on_standoff, "missing_fraction_max": missing_fraction_max},
                        twin=TwinOptions(time_scale=time_scale, seed=seed),
                        live=LiveOptions(enabled=False))   # unattended cases: recorded (build.mcap), not served
    paused = failed = None
    log.info("%s: arcloop build %s --cell twin --mode %s --model %s --out %s", case, opts.part, mode, model, out)
    try:
        code = Build(opts, resume=False).run()
    except Paused as p:      # raised before the build store exists (e.g. an unreachable plan)
        code, paused = 3, str(p)
    except Exception as e:   # noqa: BLE001 - one failed case must not lose the others
        log.exception("%s: the build failed", case)
        code, failed = 1, f"{type(e).__name__}: {e}"
    report = None
    if (out / "report.json").is_file():
        report = json.loads((out / "report.json").read_text())
    if code == 3 and paused is None:
        pauses = (report or {}).get("pauses") or []
        paused = pauses[-1] if pauses else "paused (no reason recorded)"
    elif code not in (0, 3) and failed is None:
        failed = f"arcloop build exited with {code}"
    base = 0
    rmse = np.zeros(0)
    if report is not None and (out / "plan.npz").is_file():
        is_base = np.asarray(Plan.load(out / "plan.npz").is_base, bool)
        base = int(is_base.sum())
        rows = [(e["index"], e["rmse_mm"]) for e in report.get("layers", []) if not is_base[e["index"]]]
        rmse = np.array([np.nan if r is None else r for _, r in sorted(rows)], float)
    standoff: list[int] = []
    if (out / "build.sqlite").is_file():
        with BuildStore.open(out / "build.sqlite") as store:
            standoff = sorted({int(ev["layer"]) for ev in store.events("standoff") if ev.get("layer") is not None})
    return BuildCaseResult(case, out, code, report, rmse, base, paused, failed, standoff)


def plot_rmse(results: dict[str, CaseResult | BuildCaseResult], path, real: dict[str, np.ndarray] | None = None,
              label: str = "twin") -> None:
    """Per-layer RMS error of the cases (log scale, as the study plots it), real runs dashed.

    ``results``: anything with ``rmse_mm`` per angled layer (layer 1 = the first angled layer, as
    in the real runs); a paused case's curve ends at its last layer, marked with an x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from arcloop.util.atomic import write_bytes as write_atomic
    import io

    colors = {"OC": "tab:blue", "OH": "tab:orange", "CC": "tab:green", "CH": "tab:red"}
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for name, r in results.items():
        paused = getattr(r, "paused", None) is not None
        text = f"{name} {label}" + (f" (paused, layer {r.rmse_mm.size})" if paused else "")
        ax.plot(np.arange(1, r.rmse_mm.size + 1), r.rmse_mm, color=colors.get(name), label=text)
        if paused and r.rmse_mm.size:
            ax.plot([r.rmse_mm.size], [r.rmse_mm[-1]], "x", color=colors.get(name), ms=8)
    for name, curve in (real or {}).items():
        ax.plot(np.arange(1, curve.size + 1), curve, "--", color=colors.get(name), alpha=0.7, label=f"{name} real")
    ax.set_yscale("log")
    ax.set_xlabel("layer")
    ax.set_ylabel("RMS height error (mm)")
    ax.set_title("45 degree bent tube: per-layer RMS error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(ncol=2, fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_atomic(path, buf.getvalue())
