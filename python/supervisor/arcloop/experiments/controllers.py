"""``arcloop experiment controllers``: the lab's controller against arcloop's, per part and model start.

Each case is (controller, part, model start): ``lab`` or ``arcloop`` on ``bent_tube_45``,
``bent_tube_45_lab_seam`` and ``bent_tube_90`` from the ``cold`` or the ``hot`` process model.
Through the real loop (``arcloop build PART --cell twin --controller C --model M``, one process per
case, :mod:`arcloop.commands.experiment_controllers`; :func:`read_case` takes the figures from the
build's report.json, the true ones from the twin) or in process
(:func:`run_inprocess_case`: the real Sequencer against the plant, :mod:`arcloop.experiments.inprocess`).

Robustness variants (``variant``): ``model30`` / ``modelm30`` the process model's exponent and
intercept both 30 % off (a*1.3, b*1.3 / a*0.7, b*0.7: a process YAML derived at run time), ``drop30`` 30 % of the camera
frames dropped, ``offset1s`` the camera's clock 1 s off. The last two go through the twin's options
``frame_drop_fraction`` / ``camera_time_offset_s`` (issue 15): on a twin without them the variant is
reported as not run.
"""
from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from arcloop.config.process import load_process
from arcloop.experiments.inprocess import InProcessCell, InProcessJob, TubeLayers
from arcloop.loop.build import MODELS as PROCESS_FILES
from arcloop.loop.job_watch import JobVerdict
from arcloop.experiments.paper_cases import planned_tube
from arcloop.loop.sequencer import Sequencer
from arcloop.loop.settings import DEFAULT_BETA, LoopSettings
from arcloop.loop.store import BuildStore
from arcloop.twin.calibrate import INTERLAYER_S
from arcloop.twin.plant import COLD, HOT, Plant, PlantParams, PowerLaw, default_plant_params

log = logging.getLogger("arcloop.experiments")

CONTROLLER_NAMES = ("lab", "arcloop")
PARTS = ("bent_tube_45", "bent_tube_45_lab_seam", "bent_tube_90")
MODELS = ("cold", "hot")
VARIANTS = ("model30", "modelm30", "drop30", "offset1s")
#: the share a wrong-model variant puts on the process model's a and b
MODEL_SHARE = {"model30": 0.3, "modelm30": -0.3}
#: the goal of issue 16 (true geometry): final, max over layers (mm); final at most this share of the lab's
GOAL_FINAL_MM, GOAL_MAX_MM, GOAL_SHARE_OF_LAB = 0.3, 0.8, 0.5


def part_file(part: str) -> Path:
    from arcloop.util.paths import CONFIG_DIR

    return CONFIG_DIR / "parts" / f"{part}.yaml"


@dataclass
class ControllerCase:
    """One case's figures (the keys of summary.json) and where they come from."""

    controller: str
    part: str
    model: str
    variant: str | None = None
    true_final_rmse_mm: float | None = None
    true_max_rmse_mm: float | None = None
    final_rmse_mm: float | None = None
    max_rmse_mm: float | None = None
    standoff_events: int = 0
    completed_layers: int = 0
    planned_layers: int = 0
    true_rmse_mm: list[float] = field(default_factory=list)   #: per layer (the plot)
    out: str | None = None
    note: str | None = None

    @property
    def key(self) -> str:
        return f"{self.part}:{self.model}" + (f":{self.variant}" if self.variant else "")

    def summary(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in ("true_final_rmse_mm", "true_max_rmse_mm", "final_rmse_mm", "max_rmse_mm",
                                           "standoff_events", "completed_layers", "planned_layers")}
        t = np.asarray(self.true_rmse_mm or [], float)
        t = t[np.isfinite(t)]
        if t.size >= 40:   # the final layer is one draw: how the last 20 layers sit against the goal
            d["true_last20_median_mm"] = float(np.median(t[-20:]))
            d["true_share_over_goal_after_20"] = float(np.mean(t[20:] > GOAL_FINAL_MM))
        if self.note:
            d["note"] = self.note
        return d


class WaitingCell(InProcessCell):
    """The in-process cell with the wait job of an interpass rule: the plant cools for its seconds."""

    def __init__(self, plant: Plant, plan: Any, interlayer_s: float) -> None:
        super().__init__(plant, plan, interlayer_s)
        self._waits: dict[str, float] = {}

    def dwell_job(self, i: int, seconds: float) -> InProcessJob:
        job = InProcessJob(f"TUBE_W{i + 1:03d}", np.zeros(0))
        job.files = {f"{job.main}.JBI": "\r\n".join(["/JOB", f"//NAME {job.main}", "//POS", "///NPOS 0,0,0,0,0,0",
                                                     "//INST", "///DATE 2026/01/01 00:00", "///ATTR SC,RW",
                                                     "///GROUP1 RB1", "NOP", "END", ""])}
        self._waits[job.main] = float(seconds)
        return job

    def run_job(self, name: str, end_line: int, timeout_s: float, health: Any = None, wake: Any = None) -> JobVerdict:
        if name in self._waits:
            self.plant.cool(self._waits.pop(name))
            return JobVerdict(job=name, ok=True, saw_running=True, end_line=end_line, last_job=name,
                              last_line=end_line)
        return super().run_job(name, end_line, timeout_s, health)


def _wrong(model: PowerLaw, share: float) -> PowerLaw:
    return PowerLaw(model.a * (1 + share), model.b * (1 + share))


def run_inprocess_case(controller: str, part: str, model: str, seed: int = 0, layers: int | None = None,
                       params: PlantParams | None = None, variant: str | None = None,
                       gains: dict[str, Any] | None = None, beta: float = DEFAULT_BETA,
                       interlayer_s: float = INTERLAYER_S, wait_s: float | None = None) -> ControllerCase:
    """One case in process: the real Sequencer with the named controller against a fresh plant."""
    params = params or default_plant_params()
    plan = planned_tube(layers, part_file(part))
    law = COLD if model == "cold" else HOT
    if variant in MODEL_SHARE:
        law = _wrong(law, MODEL_SHARE[variant])
    elif variant not in (None,):
        raise ValueError(f"variant {variant!r}: in process only {', '.join(MODEL_SHARE)} (frames and clocks are the "
                         f"real loop's)")
    v_nom = np.clip(law.speed(plan.dh_nom), 3.0, 17.0)
    n = plan.n_segments
    cell = WaitingCell(Plant(params, n, plan.segment_length_mm, seed=seed), plan, interlayer_s)
    source = TubeLayers(plan, v_nom, plan.layers)
    seam = load_process(PROCESS_FILES[model]).seam_bias   # the real loop's (arcloop build --model)
    loop = LoopSettings(mode="closed", controller=controller, a=law.a, b=law.b, beta=beta, missing_fraction_max=1.0,
                        pause_on_standoff=False, seam_bias_start_mm=seam.arc_start_mm,
                        seam_bias_stop_mm=seam.arc_stop_mm,
                        **({} if wait_s is None else {"interpass_wait_s": wait_s}))
    control = None
    if gains:
        from arcloop.control import controller_params, make_controller

        control = make_controller(controller, law.a, law.b, beta, **{**controller_params(loop), **gains})
    L = plan.layers
    with BuildStore.in_memory({"mode": "closed", "controller": controller}) as store:
        store.save_plan(np.array([plan.desired(i + 1) for i in range(L)]), np.tile(plan.dh_nom, (L, 1)),
                        np.tile(v_nom, (L, 1)), np.array([plan.direction(i + 1) for i in range(L)]))
        wait = None
        if controller == "arcloop" and loop.interpass_wait_s > 0:
            from arcloop.control.wait import InterpassWait

            wait = InterpassWait(loop.interpass_wait_s, cell.dwell_job, store)
        Sequencer(store, source, cell, cell, loop, cell.write_job, twin=cell, control=control, before_weld=wait).run()
        meas = np.array([store.heights(i)["error_mm"] for i in range(L)])
    true_err = np.array([r.height_mm - plan.desired(i + 1) for i, r in enumerate(cell.results)])
    t = np.sqrt(np.mean(true_err ** 2, axis=1))
    m = np.sqrt(np.nanmean(meas ** 2, axis=1))
    return ControllerCase(controller, part, model, variant, float(t[-1]), float(t.max()), float(m[-1]), float(m.max()),
                          int(sum(r.flagged for r in cell.results)), len(cell.results), L, t.tolist())


def derived_process(model: str, out_dir: Path, share: float = 0.3) -> Path:
    """The model's process YAML with its exponent a and intercept b both ``share`` off (a*1.3, b*1.3),
    written (atomically) into ``out_dir``: the robustness case of a wrong model."""
    import yaml

    from arcloop.util.atomic import write_bytes

    data = yaml.safe_load(Path(PROCESS_FILES[model]).read_text())
    model_key = data["model"] if "model" in data else data
    for key in ("a", "b"):
        if key not in model_key:
            raise ValueError(f"{PROCESS_FILES[model]}: no model key {key!r} to derive the wrong-model process from")
        model_key[key] = float(model_key[key]) * (1 + share)
    if "name" in data:
        data["name"] = f"{data['name']}_wrong{int(round(share * 100))}"
    out = Path(out_dir) / f"process_{model}_wrong{int(round(share * 100))}.yaml"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_bytes(out, yaml.safe_dump(data, sort_keys=False).encode())
    return out


def twin_options_for(variant: str | None, time_scale: float, seed: int) -> tuple[Any, str | None]:
    """The twin's options of a variant, or (None, why) when this twin cannot run it: ``drop30`` and
    ``offset1s`` need ``TwinOptions.frame_drop_fraction`` / ``camera_time_offset_s`` (issue 15)."""
    from arcloop.loop.cells import TwinOptions

    names = {f.name for f in dataclasses.fields(TwinOptions)}
    extra: dict[str, Any] = {}
    if variant == "drop30":
        if "frame_drop_fraction" not in names:
            return None, "not run: this twin has no TwinOptions.frame_drop_fraction (issue 15)"
        extra["frame_drop_fraction"] = 0.3
    elif variant == "offset1s":
        if "camera_time_offset_s" not in names:
            return None, "not run: this twin has no TwinOptions.camera_time_offset_s (issue 15)"
        extra["camera_time_offset_s"] = 1.0
    return TwinOptions(time_scale=time_scale, seed=seed, **extra), None


def read_case(case: ControllerCase, out: Path, code: int) -> ControllerCase:
    """Fills ``case`` from its build folder: report.json (figures, true ones from the twin) and the store's
    stand-off events; ``code`` is the build's exit code (0 done, 3 paused)."""
    rep_path = Path(out) / "report.json"
    if rep_path.is_file():
        rep = json.loads(rep_path.read_text())
        for k in ("true_final_rmse_mm", "true_max_rmse_mm", "final_rmse_mm", "max_rmse_mm"):
            setattr(case, k, rep.get(k))
        case.completed_layers = int(rep.get("completed_layers", 0))
        case.planned_layers = int(rep.get("planned_layers", 0))
        case.true_rmse_mm = [np.nan if e.get("true_rmse_mm") is None else float(e["true_rmse_mm"])
                             for e in rep.get("layers", [])]
        if code == 3 and case.note is None:
            pauses = rep.get("pauses") or []
            case.note = f"paused: {pauses[-1]}" if pauses else "paused"
    if (Path(out) / "build.sqlite").is_file():
        with BuildStore.open(Path(out) / "build.sqlite") as store:
            case.standoff_events = len(store.events("standoff"))
    if code not in (0, 3) and case.note is None:
        case.note = f"arcloop build exited with {code}"
    return case


def goal_check(summary: dict[str, dict[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Per arcloop case: does it meet issue 16's goal (final <= 0.3, max <= 0.8 mm true, no stand-off event,
    every layer, final <= half the lab's)?"""
    out = {}
    for key, s in summary.get("arcloop", {}).items():
        lab = summary.get("lab", {}).get(key, {})
        f, m = s.get("true_final_rmse_mm"), s.get("true_max_rmse_mm")
        lf = lab.get("true_final_rmse_mm")
        out[key] = {"final_ok": f is not None and f <= GOAL_FINAL_MM, "max_ok": m is not None and m <= GOAL_MAX_MM,
                    "no_standoff": s.get("standoff_events", 1) == 0,
                    "all_layers": bool(s.get("planned_layers"))
                    and s.get("completed_layers") == s.get("planned_layers"),
                    "half_of_lab": f is not None and lf is not None and f <= GOAL_SHARE_OF_LAB * lf}
        out[key]["met"] = all(out[key].values())
    return out


def plot_cases(cases: list[ControllerCase], path: Path) -> None:
    """Per-layer true RMS error, one panel per part, lab dashed and arcloop solid, cold blue and hot red."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from arcloop.util.atomic import write_bytes

    parts = [p for p in PARTS if any(c.part == p for c in cases)]
    fig, axes = plt.subplots(1, max(1, len(parts)), figsize=(5 * max(1, len(parts)), 4), dpi=110, squeeze=False)
    for ax, part in zip(axes[0], parts):
        for c in cases:
            if c.part != part or not c.true_rmse_mm:
                continue
            style = "--" if c.controller == "lab" else "-"
            color = {"cold": "tab:blue", "hot": "tab:red"}[c.model]
            if c.variant:
                color = {"model30": "tab:green", "modelm30": "tab:olive", "drop30": "tab:purple",
                         "offset1s": "tab:brown"}[c.variant]
            y = np.asarray(c.true_rmse_mm, float)
            label = f"{c.controller} {c.key.split(':', 1)[1]}"
            ax.plot(np.arange(1, y.size + 1), y, style, color=color, lw=1, label=label)
        ax.axhline(GOAL_FINAL_MM, color="k", lw=0.6, ls=":")
        ax.set_yscale("log")
        ax.set_title(part)
        ax.set_xlabel("layer")
        ax.set_ylabel("true RMS height error (mm)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_bytes(path, buf.getvalue())
