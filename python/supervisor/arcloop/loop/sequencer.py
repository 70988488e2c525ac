"""The layer sequencer: the closed loop, one layer at a time, every step recorded.

    plan -> speeds -> job -> robot -> (daemon: frames -> flame -> heights) -> error -> next speeds

Per layer: compute the speeds (nominal, or corrected from the previous layer's measured
error through the daemon's speed service), write and validate the job, record it, tell the
daemon the layer's geometry, upload, start, wait for the job to end, save the twin part,
collect the heights, record them, go on. It pauses, and says why, instead of guessing:
when the daemon is gone, a job fails validation, a layer's heights are missing beyond the
configured fraction, or the torch stand-off limit is hit. Ctrl-C stops at the next layer
boundary with everything saved.
"""
from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from arcloop.loop.control_law import certified_speeds, corrected_targets, speed_request
from arcloop.loop.settings import LoopSettings
from arcloop.loop.store import BuildStore

log = logging.getLogger("arcloop.sequencer")


class Paused(RuntimeError):
    """The build stopped on purpose; the message says why and what to do."""


# ---- what the sequencer talks to (the real cell and the in-process experiments alike) -------------

class Controller(Protocol):
    """The robot controller: upload a layer's jobs, run the main one until its end."""

    def upload(self, files: dict[str, str]) -> None: ...
    def run_job(self, name: str, timeout_s: float) -> None: ...


class Daemon(Protocol):
    """The measurement and speed-planning daemon (arcloopd over Zenoh: arcloop.daemon.link.DaemonLink)."""

    def alive(self) -> bool: ...
    def speed_plan(self, request: dict[str, Any]) -> dict[str, Any]: ...
    def begin_layer(self, layer: dict[str, Any]) -> dict[str, Any]: ...
    def heights(self, layer: int, timeout_s: float) -> dict[str, Any] | None: ...


class Twin(Protocol):
    """What only the twin can tell: the part's state (to resume the plant) and its ground-truth flags."""

    def part_state(self) -> bytes | None: ...
    def standoff_flag(self, layer: int) -> str | None: ...


class WrittenJob(Protocol):
    """A layer's validated job files: ``main`` is started; ``segment_lines[k]`` = (job, line) of segment k."""

    main: str
    files: dict[str, str]
    segment_lines: Sequence[tuple[str, int]]


class LayerSource(Protocol):
    """The plan, per layer (layer 0 = the first layer on the base): h_d, dh_nom, v_nom, direction, geometry."""

    layers: int

    def layer(self, i: int) -> dict[str, Any]: ...


#: (layer, plan layer, speeds) -> the validated job, or raises Paused: nothing is sent
JobWriter = Callable[[int, dict, np.ndarray], WrittenJob]


@dataclass
class LayerOutcome:
    layer: int
    rmse_mm: float | None
    missing: int
    wall_s: float


def _rmse(e: np.ndarray) -> float | None:
    good = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(good ** 2))) if good.size else None


class Sequencer:
    def __init__(self, store: BuildStore, plan: LayerSource, controller: Controller, daemon: Daemon,
                 settings: LoopSettings, write_job: JobWriter, twin: Twin | None = None,
                 progress: Callable[[LayerOutcome, int], None] | None = None,
                 on_layer_done: Callable[[int], None] | None = None) -> None:
        self.store = store
        self.plan = plan
        self.controller = controller
        self.daemon = daemon
        self.s = settings
        self.write_job = write_job
        self.twin = twin
        self.progress = progress
        self.on_layer_done = on_layer_done
        self._stop_requested = False

    # ---- Ctrl-C: finish the layer in progress, then stop --------------------------------
    def request_stop(self, *_: object) -> None:
        if not self._stop_requested:
            print("\narcloop: stopping after this layer (Ctrl-C again to abort now)", file=sys.stderr)
            self._stop_requested = True
        else:
            raise KeyboardInterrupt

    # ---- the speeds of one layer ---------------------------------------------------------
    def speeds(self, i: int, pl: dict) -> tuple[np.ndarray, np.ndarray, dict]:
        """(dh_target, speeds, solver info) for layer i: the control law (arcloop.loop.control_law)."""
        dh_nom = np.asarray(pl["dh_nom"], float)
        v_nom = np.asarray(pl["v_nom"], float)
        if self.s.mode == "open" or i == 0:
            return dh_nom, v_nom, {"source": "nominal"}
        targets = corrected_targets(dh_nom, self.store.heights(i - 1)["error_mm"])
        if targets.measured_segments == 0:
            return dh_nom, v_nom, {"source": "nominal", "reason": "no measured segment in the previous layer"}
        s = self.s
        answer = self.daemon.speed_plan(speed_request(targets, v_nom, s.a, s.b, s.v_min_mm_s, s.v_max_mm_s, s.beta))
        info = {k: answer[k] for k in ("status", "converged", "objective", "kkt_residual", "iterations") if k in answer}
        info["source"] = "daemon speed service"
        v = certified_speeds(answer, dh_nom.size, s.v_min_mm_s, s.v_max_mm_s)
        if v is None:
            # Never send an uncertified profile: the lab's fallback, the nominal speeds.
            self.store.event("solver_fallback", f"speed solve {answer.get('status')}: using the nominal speeds",
                             layer=i, data=info)
            info["source"] = "nominal (solver fallback)"
            return targets.dh_target_mm, v_nom, info
        return targets.dh_target_mm, v, info

    # ---- one layer -----------------------------------------------------------------------
    def run_layer(self, i: int) -> LayerOutcome:
        t0 = time.monotonic()
        rec = self.store.layer(i)
        pl = self.plan.layer(i)
        just_welded = False
        if rec.state in ("planned", "job_written", "started"):
            if rec.state == "started" and self.twin is None:
                raise Paused(f"layer {i} was started but did not finish (the build stopped mid-layer): inspect the "
                             f"part; it will not be welded again automatically")
            if not self.daemon.alive():
                raise Paused(f"layer {i}: the daemon is gone (no liveliness token): not starting a job")
            dh_target, v, info = self.speeds(i, pl)
            written = self.write_job(i, pl, v)  # validated, or raises: nothing is sent
            self.store.write_job(i, dh_target, v, info, written.main, "".join(written.files.values()))
            self.daemon.begin_layer({"layer": i, "job": written.main,
                                     "segment_lines": [[name, line] for name, line in written.segment_lines],
                                     **pl.get("geometry", {})})
            self.controller.upload(written.files)
            self.store.mark_started(i)
            self.store.event("job_sent", f"job {written.main} started", layer=i)
            self.controller.run_job(written.main, self.s.job_timeout_s)
            state = self.twin.part_state() if self.twin is not None else None
            self.store.mark_welded(i, state)
            rec = self.store.layer(i)
            just_welded = True
        # welded before a restart: its heights may have died with the old daemon
        resumed_welded = rec.state == "welded" and not just_welded
        if rec.state == "welded":
            msg = self.daemon.heights(i, self.s.heights_timeout_s if not resumed_welded else 2.0)
            n = len(pl["h_d"])
            if msg is None:
                h = np.full(n, np.nan)
                count = np.zeros(n, int)
                spread = np.full(n, np.nan)
                self.store.event("heights_missing", "the daemon sent no heights for this layer", layer=i)
            else:
                h = np.array([np.nan if x is None else x for x in msg["height_mm"]], float)
                count = np.asarray(msg.get("count", [0] * n), int)
                spread = np.array([np.nan if x is None else x for x in msg.get("spread_mm", [None] * n)], float)
            e = h - np.asarray(pl["h_d"], float)
            self.store.complete_layer(i, h, e, count, spread)
            missing = int(np.sum(~np.isfinite(h)))
            if self.twin is not None:
                flag = self.twin.standoff_flag(i)
                if flag and self.s.pause_on_standoff:
                    raise Paused(flag)
                if flag:
                    self.store.event("standoff", flag.removesuffix(": stopped") + ": going on", layer=i)
            if resumed_welded and missing:
                # The build stopped between the weld and its heights: the layer is on the part and is
                # not welded again; its heights died with the old daemon.
                self.store.event("heights_lost", f"{missing} segments without heights after the restart", layer=i)
            elif missing > self.s.missing_fraction_max * n:
                why = (f"layer {i}: {missing} of {n} segments have no height (limit "
                       f"{self.s.missing_fraction_max:.0%}): check the camera and the daemon, then resume")
                raise Paused(why)
            return LayerOutcome(i, _rmse(e), missing, time.monotonic() - t0)
        return LayerOutcome(i, _rmse(self.store.heights(i)["error_mm"]), 0, 0.0)

    # ---- the build -----------------------------------------------------------------------
    def run(self, first: int | None = None, last: int | None = None) -> str:
        """Runs layers until the plan is done ("complete"), Ctrl-C ("stopped"), or a pause."""
        start = self.store.first_incomplete_layer() if first is None else first
        if start is None:
            return "complete"
        end = self.plan.layers if last is None else min(last, self.plan.layers)
        # Ctrl-C finishes the layer (signals can be set from the main thread only: experiments may run elsewhere)
        main_thread = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, self.request_stop) if main_thread else None
        try:
            from arcloop.daemon.link import DaemonUnavailable
            from arcloop.dx200.client import Dx200Error

            for i in range(start, end):
                try:
                    outcome = self.run_layer(i)
                except Paused as p:
                    self.store.event("pause", str(p), layer=i)
                    raise
                except DaemonUnavailable as e:
                    raise Paused(f"layer {i}: {e}") from None
                except Dx200Error as e:
                    raise Paused(f"layer {i}: the controller: {e}") from None
                if self.progress:
                    self.progress(outcome, end)
                if self.on_layer_done:
                    self.on_layer_done(i)
                if self._stop_requested:
                    self.store.event("stop", f"stopped by the user after layer {i}", layer=i)
                    return "stopped"
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, old)
        return "complete" if self.store.first_incomplete_layer() is None else "partial"


class ProgressBar:
    """One line on stderr: layer, RMS error, ETA."""

    def __init__(self, total: int, stream=None) -> None:
        self.total = total
        self.stream = stream or sys.stderr
        self.t0 = time.monotonic()
        self.done = 0
        self.eta_s = 0.0

    def __call__(self, outcome: LayerOutcome, end: int) -> None:
        self.done += 1
        elapsed = time.monotonic() - self.t0
        left = max(0, end - outcome.layer - 1)
        eta = elapsed / self.done * left
        self.eta_s = eta
        frac = (outcome.layer + 1) / self.total
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        rmse = "  n/a  " if outcome.rmse_mm is None else f"{outcome.rmse_mm:5.2f} mm"
        line = (f"\rlayer {outcome.layer + 1:4d}/{self.total} [{bar}] rmse {rmse}  "
                f"missing {outcome.missing:2d}  ETA {int(eta // 60):d}:{int(eta % 60):02d}")
        end_char = "\n" if outcome.layer + 1 >= end else ""
        self.stream.write(line + end_char)
        self.stream.flush()
