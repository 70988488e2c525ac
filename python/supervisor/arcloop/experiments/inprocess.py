"""The twin's plant behind in-process fakes of the controller and the daemon, for the real Sequencer.

``arcloop experiment paper-cases --in-process`` and the twin's calibration run the same layer loop
as ``arcloop build`` (:class:`arcloop.loop.sequencer.Sequencer`, the control law of
:mod:`arcloop.loop.control_law`, a build store) with no daemon, camera or controller process: the
speed plan is solved by the same core optimizer the daemon runs, the "controller" deposits the job's
speeds on the plant, and the "daemon" reports the plant's measured heights. About a second a case.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from arcloop import core
from arcloop.loop.job_watch import JobVerdict
from arcloop.twin.plant import LayerResult, Plant


@dataclass
class TubePlan:
    """The nominal plan of an angled-layer tube in the flattened frame (mm).

    dh_nom[k]: target increment of segment k (same every layer); desired height of layer i
    (1-based) is ``i * dh_nom``; ``directions[i-1]`` the travel direction of layer i.
    """

    dh_nom: np.ndarray
    segment_length_mm: np.ndarray
    layers: int
    theta_rad: float
    directions: np.ndarray

    @property
    def n_segments(self) -> int:
        return self.dh_nom.size

    def desired(self, layer: int) -> np.ndarray:
        return layer * self.dh_nom

    def direction(self, layer: int) -> int:
        return int(self.directions[layer - 1])


@dataclass
class InProcessJob:
    """A layer's "job": its speeds, handed from the job writer to the controller in this process."""

    main: str
    speeds_mm_s: np.ndarray
    files: dict[str, str] = field(default_factory=dict)
    segment_lines: list[tuple[str, int]] = field(default_factory=list)


class TubeLayers:
    """The sequencer's view of a :class:`TubePlan` (sequencer layer i = tube layer i + 1)."""

    def __init__(self, plan: TubePlan, v_nom_mm_s: np.ndarray, layers: int | None = None) -> None:
        self.plan = plan
        self.layers = plan.layers if layers is None else min(int(layers), plan.layers)
        self.v_nom = np.asarray(v_nom_mm_s, float)

    def layer(self, i: int) -> dict[str, Any]:
        return {"h_d": self.plan.desired(i + 1), "dh_nom": self.plan.dh_nom, "v_nom": self.v_nom,
                "direction": self.plan.direction(i + 1), "geometry": {}}


class InProcessCell:
    """Controller, daemon, twin and job writer of one in-process build on a fresh :class:`Plant`.

    Implements the sequencer's Controller, Daemon and Twin protocols and its JobWriter.
    """

    def __init__(self, plant: Plant, plan: TubePlan, interlayer_s: float) -> None:
        self.plant = plant
        self.plan = plan
        self.interlayer_s = interlayer_s
        self.results: list[LayerResult] = []
        self.measured_mm: dict[int, np.ndarray] = {}
        self._jobs: dict[str, InProcessJob] = {}
        self._layer: int | None = None
        self._armed_job: dict[int, str] = {}

    # ---- job writer ---------------------------------------------------------------------
    def write_job(self, i: int, pl: dict, v: np.ndarray) -> InProcessJob:
        job = InProcessJob(f"TUBE_L{i + 1:03d}", np.asarray(v, float).copy())
        job.files = {f"{job.main}.JBI": "/JOB\r\n//NAME " + job.main + "\r\n//POS\r\n///NPOS 0,0,0,0,0,0\r\n//INST\r\n"
                     "///DATE 2026/01/01 00:00\r\n///ATTR SC,RW\r\n///GROUP1 RB1\r\nNOP\r\nEND\r\n"}
        self._jobs[job.main] = job
        return job

    # ---- controller ---------------------------------------------------------------------
    def prepare(self) -> None:
        pass  # nothing to clear: the in-process controller has no alarms or holds

    def upload(self, files: dict[str, str]) -> None:
        pass  # the job travels in self._jobs: there is no controller file system here

    def stop(self) -> dict[str, Any]:
        return {"commands": [], "confirmed": True}   # the in-process plant never moves on its own

    def run_job(self, name: str, end_line: int, timeout_s: float, health: Any = None, wake: Any = None) -> JobVerdict:
        self._deposit(name)
        return JobVerdict(job=name, ok=True, saw_running=True, end_line=end_line, last_job=name, last_line=end_line)

    def _deposit(self, name: str) -> None:
        i = self._layer
        assert i is not None, "run_job before begin_layer"
        tube_layer = i + 1
        if self.results:
            self.plant.cool(self.interlayer_s)
        res = self.plant.deposit_layer(self._jobs.pop(name).speeds_mm_s, self.plan.direction(tube_layer),
                                       planned_surface_mm=self.plan.desired(tube_layer - 1))
        self.results.append(res)
        self.measured_mm[i] = self.plant.measure(direction=self.plan.direction(tube_layer))

    # ---- daemon -------------------------------------------------------------------------
    def alive(self) -> bool:
        return True

    def begin_layer(self, layer: dict[str, Any]) -> dict[str, Any]:
        self._layer = int(layer["layer"])
        self._armed_job[self._layer] = str(layer["job"])   # the real daemon's heights name the armed job
        return {"armed": self._layer}

    def speed_plan(self, request: dict[str, Any]) -> dict[str, Any]:
        """What the daemon's speed service answers, from the same core optimizer."""
        res = core.solve_speed_profile(np.asarray(request["dh_target"], float), request["a"], request["b"],
                                       request["v_min"], request["v_max"], request["beta"],
                                       v0=np.asarray(request["v0"], float),
                                       weights=np.asarray(request["weights"], float))
        return {"v": np.asarray(res.v, float).tolist(), "status": res.status, "converged": res.converged,
                "objective": res.objective, "kkt_residual": res.kkt_residual, "iterations": res.iterations}

    def wait_heights(self, layer: int, timeout_s: float) -> bool:
        return layer in self.measured_mm   # measured when the job ran: nothing to wait for

    def heights(self, layer: int, timeout_s: float) -> dict[str, Any] | None:
        h = self.measured_mm.get(layer)
        if h is None:
            return None
        return {"layer": layer, "job": self._armed_job.get(layer), "height_mm": h.tolist(), "count": [1] * h.size,
                "spread_mm": [0.0] * h.size}

    # ---- twin ---------------------------------------------------------------------------
    def part_state(self) -> bytes | None:
        return None  # nothing to resume: an in-process build runs start to end

    def standoff(self, layer: int) -> tuple[float, float] | None:
        res = self.results[layer] if layer < len(self.results) else None
        if res is None or not res.flagged:
            return None
        return float(np.max(res.ctwd_mm)), float(self.plant.params.standoff_limit_mm)
