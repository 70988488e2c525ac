"""The published study's four cases on the 45 degree tube, run in-process against the twin's plant.

OC / OH: open loop, nominal speeds from the cold / hot model. CC / CH: closed loop, each
layer's speeds solved from the previous layer's measured heights with the cold / hot model
(DESIGN.md section 1: ``dh_d[i] = dh_nom[i] - e[i-1]``, minimise
``||dh_d - f(v)||^2 + beta ||D v||^2`` within ``[v_min, v_max]``, nominal speeds as the
initial guess, falling back to them when the solver fails).

Two ways to run a case:

- :func:`run_case_build` (the default of ``arcloop experiment paper-cases``): the real loop, the
  same as ``arcloop build PART --cell twin --mode open|closed --model cold|hot``: the daemon
  arcloopd, the twin cell process (DX200 emulator, plant, IR camera) and the supervisor over
  Zenoh and the DX200 protocols, one build folder (build.sqlite, report.json) per case. Its
  figures are read back from the case's ``report.json``.
- :func:`run_case` (``--in-process``): the plant, planner and optimizer driven directly, no
  daemon, no camera (about a second per case; used by the fast tests).

The part is ``config/parts/bent_tube_45_lab_seam.yaml`` (:data:`DEFAULT_PART`): the demo tube
with the seam where the lab had it. In-process, the nominal plan comes from the project's planner
(:func:`planned_tube`) and the speeds from the project's optimizer
(``arcloop.core.solve_speed_profile``, :func:`solve_speeds`); the closed-form geometry
(:func:`nominal_tube_plan`) and SciPy's L-BFGS-B remain as the fallbacks/references.
"""
from __future__ import annotations

import functools
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from arcloop.twin.plant import COLD, HOT, Plant, PlantParams, PowerLaw, default_plant_params

log = logging.getLogger("arcloop.experiments")

CASES = ("OC", "OH", "CC", "CH")
CASES_OF_RUN = {"OH": "OH", "CC": "CC", "CH": "CH", "OC": "OC"}
CASE_MODES = {"OC": ("open", "cold"), "OH": ("open", "hot"), "CC": ("closed", "cold"), "CH": ("closed", "hot")}
INTERLAYER_S = 10.0          # torch return / positioner move between layers (arc off), s


@dataclass
class TubePlan:
    """The nominal plan of an angled-layer tube in the flattened frame (mm).

    dh_nom[k]: target increment of segment k (same every layer); desired height of layer i
    (1-based) is ``i * dh_nom``; direction alternates, +1 first.
    """

    dh_nom: np.ndarray
    segment_length_mm: np.ndarray
    layers: int
    theta_rad: float

    @property
    def n_segments(self) -> int:
        return self.dh_nom.size

    def desired(self, layer: int) -> np.ndarray:
        return layer * self.dh_nom

    directions: np.ndarray | None = None   # per layer (1-based layer i at [i-1]); default alternating, +1 first

    def direction(self, layer: int) -> int:
        if self.directions is not None:
            return int(self.directions[layer - 1])
        return 1 if layer % 2 == 1 else -1


def nominal_tube_plan(layers: int = 105, diameter_mm: float = 50.0, dh_max: float = 1.859, dh_min: float = 1.486,
                      points: int = 50, segments: int = 48) -> TubePlan:
    """Closed-form angled-layer geometry (DESIGN.md section 2), stand-in for ``arcloop.planner``.

    Points on the tube's circle, phase chosen so the seam (segment 0) is next to the thin
    (inner) side as in the real builds; a point's target increment is its distance to the
    rotation axis times sin(theta).
    """
    theta = float(np.arcsin((dh_max - dh_min) / diameter_mm))
    por = dh_max / np.tan(theta) - diameter_mm / 2
    r = diameter_mm / 2
    phi = np.pi + 2 * np.pi * (np.arange(segments) + 1.0) / points     # segment end points
    dist = por + r * np.cos(phi)
    dh = dist * np.sin(theta)
    chord = 2 * r * np.sin(np.pi / points)
    return TubePlan(dh, np.full(segments, chord), layers, theta)


@functools.lru_cache(maxsize=4)
def _plan(part_file: str):
    from arcloop.util.paths import CONFIG_DIR
    from arcloop.plan.planner import load_part, plan_part
    from arcloop.config.process import load_process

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
    tp = TubePlan(dh[0].copy(), chord, n_layers, float(plan.layer_angle_rad))
    tp.directions = np.asarray(plan.directions[angled][:n_layers], int)
    return tp


def default_plan(layers: int | None, part_file: str | Path | None = None) -> TubePlan:
    """The planner's tube when it is available, else the closed-form stand-in."""
    try:
        return planned_tube(layers, part_file)
    except ImportError:
        log.info("arcloop.planner not available: closed-form tube geometry")
        return nominal_tube_plan(105 if layers is None else layers)


def solve_speeds(dh_target: np.ndarray, model: PowerLaw, v_min: float, v_max: float, beta: float,
                 v0: np.ndarray, reference: bool = False) -> tuple[np.ndarray, bool]:
    """Speed profile for the targets: ``arcloop.core.solve_speed_profile`` (the project's optimizer)
    when built, else SciPy's L-BFGS-B (what the lab used). Returns (speeds, ok)."""
    solver = None
    if not reference:
        try:
            from arcloop import core
            solver = getattr(core, "solve_speed_profile", None)
        except ImportError:
            solver = None
    if solver is not None:
        return _solve_core(solver, dh_target, model, v_min, v_max, beta, v0)
    from scipy.optimize import minimize

    c = float(np.exp(model.b))
    a = model.a

    def fun(v):
        r = dh_target - c * v ** a
        dv = np.diff(v)
        g = -2 * r * a * c * v ** (a - 1)
        g[:-1] -= 2 * beta * dv
        g[1:] += 2 * beta * dv
        return float(r @ r + beta * dv @ dv), g

    x0 = np.clip(v0, v_min, v_max)
    res = minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=[(v_min, v_max)] * x0.size,
                   options={"maxiter": 500, "ftol": 1e-12, "gtol": 1e-9})
    ok = bool(res.success) and np.all(np.isfinite(res.x))
    return (np.clip(res.x, v_min, v_max) if ok else x0), ok


def _solve_core(solver, dh_target, model, v_min, v_max, beta, v0):
    res = solver(np.asarray(dh_target, float), model.a, model.b, v_min, v_max, beta,
                 v0=np.clip(np.asarray(v0, float), v_min, v_max))
    v = np.asarray(res.v, dtype=float)
    # the lab fell back to the nominal speeds when the optimiser failed; "solved_inaccurate" is kept
    ok = bool(np.all(np.isfinite(v)) and str(res.status).startswith("solved"))
    return (v if ok else np.clip(v0, v_min, v_max)), ok


@dataclass
class CaseSettings:
    v_min: float = 3.0          # mm/s (the closed-loop bounds of the study)
    v_max: float = 17.0
    beta: float = 0.11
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
    """Builds the tube with one of the four cases against a fresh plant."""
    if case not in CASES:
        raise ValueError(f"case: expected one of {CASES}, got {case!r}")
    params = params or default_plant_params()
    s = settings or CaseSettings()
    plan = plan or default_plan(layers)
    layers = min(layers, plan.layers)
    model = COLD if case[1] == "C" else HOT
    closed = case[0] == "C"
    v_nom = model.speed(plan.dh_nom)
    if closed:
        v_nom = np.clip(v_nom, s.v_min, s.v_max)
    plant = Plant(params, plan.n_segments, plan.segment_length_mm, seed=seed)
    n = plan.n_segments
    meas_err = np.zeros((layers, n))
    true_err = np.zeros((layers, n))
    speeds = np.zeros((layers, n))
    flagged, failures = [], 0
    e_prev = None
    for i in range(1, layers + 1):
        v = v_nom
        if closed and e_prev is not None:
            v, ok = solve_speeds(plan.dh_nom - e_prev, model, s.v_min, s.v_max, s.beta, v_nom)
            failures += 0 if ok else 1
        if i > 1:
            plant.cool(s.interlayer_s)
        res = plant.deposit_layer(v, plan.direction(i), planned_surface_mm=plan.desired(i - 1))
        measured = plant.measure(direction=plan.direction(i))
        speeds[i - 1] = v
        true_err[i - 1] = res.height_mm - plan.desired(i)
        meas_err[i - 1] = measured - plan.desired(i)
        e_prev = meas_err[i - 1]
        if res.flagged:
            flagged.append(i)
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
    from arcloop.loop.build import Build, BuildOptions
    from arcloop.plan.planner import Plan
    from arcloop.loop.sequencer import Paused

    if case not in CASES:
        raise ValueError(f"case: expected one of {CASES}, got {case!r}")
    out = Path(out)
    if (out / "build.sqlite").exists():
        raise ValueError(f"{out / 'build.sqlite'} exists: the case folder already holds a build (choose a new --out)")
    s = settings or CaseSettings()
    mode, model = CASE_MODES[case]
    opts = BuildOptions(part=str(part or default_part()), cell="twin", mode=mode, model=model, out=out,
                        layers=layers, beta=s.beta, v_min=s.v_min, v_max=s.v_max, time_scale=time_scale, seed=seed,
                        pause_on_standoff=pause_on_standoff, missing_fraction_max=missing_fraction_max)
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
        from arcloop.loop.store import BuildStore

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
