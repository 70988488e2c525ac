"""The layer sequencer: the closed loop, one layer at a time, every step recorded.

    plan -> speeds -> job -> robot -> (daemon: frames -> flame -> heights) -> error -> next speeds

Per layer: compute the speeds (nominal, or corrected from the previous layer's measured
error through the daemon's speed service), write and validate the jobs, record them, upload,
move the camera robot (its own job), tell the daemon the layer's geometry, start the weld job
and watch it to its END (:mod:`arcloop.loop.job_watch`), save the twin part, collect the
heights, record them, check the stand-off from the measured surface, go on.

It pauses, and says why, instead of guessing: when the daemon is gone, a job fails validation
or does not run to its END (alarm, hold, stop, lost state stream or camera), a layer's heights
are missing beyond the configured fraction, or the torch would stand past the stand-off limits.
Every way out of a layer that is not a finished build stops the robot first: HOLD, then servo
off, recorded as a ``controller_stop`` event (:meth:`Sequencer.run`, the one place). Ctrl-C
stops at the next layer boundary with everything saved; a second Ctrl-C stops the robot now.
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

from arcloop.config.cell import SafetyConfig
from arcloop.loop.heights_check import check_heights
from arcloop.loop.control_law import certified_speeds, speed_request
from arcloop.loop.job_watch import HealthCheck, JobVerdict, StreamWatch
from arcloop.loop.settings import LoopSettings
from arcloop.loop.standoff import measured_standoff
from arcloop.loop.store import BuildStore

log = logging.getLogger("arcloop.sequencer")


class Paused(RuntimeError):
    """The build stopped on purpose; the message says why and what to do."""


# ---- what the sequencer talks to (the real cell and the in-process experiments alike) -------------

class Controller(Protocol):
    """The robot controller (arcloop.loop.cells.ControllerLink on a cell)."""

    def prepare(self) -> None: ...
    def upload(self, files: dict[str, str]) -> None: ...
    def run_job(self, name: str, end_line: int, timeout_s: float, health: HealthCheck | None = None,
                wake: Callable[[float], bool] | None = None) -> JobVerdict: ...
    def stop(self) -> dict[str, Any]: ...


class Daemon(Protocol):
    """The measurement and speed-planning daemon (arcloopd over Zenoh: arcloop.daemon.link.DaemonLink)."""

    def alive(self) -> bool: ...
    def speed_plan(self, request: dict[str, Any]) -> dict[str, Any]: ...
    def begin_layer(self, layer: dict[str, Any]) -> dict[str, Any]: ...
    def heights(self, layer: int, timeout_s: float) -> dict[str, Any] | None: ...
    def wait_heights(self, layer: int, timeout_s: float) -> bool: ...


class Twin(Protocol):
    """What only the twin can tell: the part's state (to resume the plant) and its ground truth."""

    def part_state(self) -> bytes | None: ...
    def standoff(self, layer: int) -> tuple[float, float] | None: ...   #: (max CTWD, limit) mm when past it


class WrittenJob(Protocol):
    """A layer's validated job files: ``main`` is the weld job; ``camera_job`` (or None) moves the camera
    robot first; ``segment_lines[k]`` = (job, line) of segment k."""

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


def end_line_of(text: str, name: str) -> int:
    """The line number (NOP = 0) of the END of job text ``text``."""
    from arcloop.inform.parser import parse_job

    job = parse_job(text, name)
    ends = [inst.index for inst in job.instructions if inst.op == "END"]
    if not ends:
        raise Paused(f"job {name} has no END line: nothing was sent")
    return ends[-1]


class JobAborted(Paused):
    """A job did not run to its END (the verdict says how)."""

    def __init__(self, message: str, verdict: JobVerdict) -> None:
        super().__init__(message)
        self.verdict = verdict


class Sequencer:
    def __init__(self, store: BuildStore, plan: LayerSource, controller: Controller, daemon: Daemon,
                 settings: LoopSettings, write_job: JobWriter, twin: Twin | None = None,
                 progress: Callable[[LayerOutcome, int], None] | None = None,
                 on_layer_done: Callable[[int], None] | None = None, safety: SafetyConfig | None = None,
                 dry_run: bool = False, reweld_aborted: bool = False,
                 before_weld: Callable[[int, Callable[[int, Any, str], JobVerdict]], None] | None = None,
                 control: Any = None) -> None:
        from arcloop.control import controller_params, make_controller

        self.store = store
        self.plan = plan
        self.controller = controller
        self.daemon = daemon
        self.s = settings
        self.write_job = write_job
        self.twin = twin
        self.progress = progress
        self.on_layer_done = on_layer_done
        self.safety = safety or SafetyConfig()
        self.dry_run = dry_run
        self.reweld_aborted = reweld_aborted
        self.before_weld = before_weld
        #: the layer-to-layer controller (arcloop.control): the settings' unless given
        self.control = control or make_controller(settings.controller, settings.a, settings.b, settings.beta,
                                                  **controller_params(settings))
        #: heights messages refused at the boundary (arcloop.loop.heights_check); each paused its layer
        self.bad_messages = 0
        self._stop_requested = False
        self._uploaded: dict[str, str] = {}   #: the files of the layer's upload (name -> text)

    # ---- Ctrl-C: finish the layer in progress, then stop --------------------------------
    def request_stop(self, *_: object) -> None:
        if not self._stop_requested:
            print("\narcloop: stopping after this layer (Ctrl-C again to stop the robot now)", file=sys.stderr)
            self._stop_requested = True
        else:
            raise KeyboardInterrupt

    # ---- the speeds of one layer ---------------------------------------------------------
    def speeds(self, i: int, pl: dict) -> tuple[np.ndarray, np.ndarray, dict]:
        """(dh_target, speeds, solver info) for layer i: the control law (arcloop.loop.control_law)."""
        dh_nom = np.asarray(pl["dh_nom"], float)
        v_nom = np.asarray(pl["v_nom"], float)
        if self.s.mode == "open" or i == 0 or pl.get("is_base"):
            return dh_nom, v_nom, {"source": "nominal"}
        from arcloop.control.base import history_from_store

        req = self.control.request(i, pl, history_from_store(self.store, self.plan.layer, i))
        targets = req.targets
        if targets.measured_segments == 0:
            return dh_nom, v_nom, {"source": "nominal", "reason": "no measured segment in the previous layer"}
        s = self.s
        answer = self.daemon.speed_plan(speed_request(targets, v_nom, req.a, req.b, s.v_min_mm_s, s.v_max_mm_s,
                                                      req.beta))
        info = {k: answer[k] for k in ("status", "converged", "objective", "kkt_residual", "iterations") if k in answer}
        info["source"] = "daemon speed service"
        info.update(req.info)
        goal = targets.dh_target_mm if req.goal_mm is None else req.goal_mm
        v = certified_speeds(answer, dh_nom.size, s.v_min_mm_s, s.v_max_mm_s)
        if v is None:
            # Never send an uncertified profile: the lab's fallback, the nominal speeds.
            self.store.event("solver_fallback", f"speed solve {answer.get('status')}: using the nominal speeds",
                             layer=i, data=info)
            info["source"] = "nominal (solver fallback)"
            return goal, v_nom, info
        return goal, v, info

    # ---- the health of the layer while a job runs -------------------------------------------
    def _health(self, watch_streams: bool) -> HealthCheck:
        counters = getattr(self.daemon, "stream_counters", None)
        streams = (StreamWatch(counters, self.safety.stream_timeout_s)
                   if watch_streams and counters is not None else None)

        def check(running: bool) -> str | None:
            if not self.daemon.alive():
                return "the daemon is gone (its liveliness token was lost)"
            return streams(running) if streams is not None else None
        return check

    def _run_job(self, i: int, name: str, written: WrittenJob, what: str, watch_streams: bool) -> JobVerdict:
        fname = next((f for f in written.files if f.upper() == f"{name.upper()}.JBI"), None)
        if fname is None:
            raise Paused(f"layer {i}: job {name} is not among the layer's files: nothing was started")
        end = end_line_of(written.files[fname], name)
        # the weld job: the daemon's heights (it saw the job end in the state stream) bring the next poll forward
        wake = (lambda s: bool(self.daemon.wait_heights(i, s))) if watch_streams else None
        verdict = self.controller.run_job(name, end, self.s.job_timeout_s, self._health(watch_streams), wake)
        self.store.event("job_verdict", f"{what} job {name}: {'ran to its END' if verdict.ok else verdict.reason}",
                         layer=i, data=verdict.as_dict())
        if not verdict.ok:
            raise JobAborted(f"layer {i}: {what} job: {verdict.reason}", verdict)
        return verdict

    def run_extra_job(self, i: int, written: WrittenJob, what: str) -> JobVerdict:
        """Uploads and runs a job of layer ``i`` that is not its weld job (a wait), verified like every job; a
        job the layer's upload already carried, text for text, is not sent again."""
        if any(self._uploaded.get(f) != text for f, text in written.files.items()):
            self.controller.upload(written.files)
        return self._run_job(i, written.main, written, what, watch_streams=False)

    # ---- one layer -----------------------------------------------------------------------
    def run_layer(self, i: int) -> LayerOutcome:
        t0 = time.monotonic()
        rec = self.store.layer(i)
        pl = self.plan.layer(i)
        just_welded = False
        if rec.state in ("planned", "job_written", "started", "aborted"):
            if rec.state in ("started", "aborted") and self.twin is None and not self.reweld_aborted:
                why = self.store.abort_reason(i) or "the build stopped mid-layer"
                raise Paused(f"layer {i} did not finish ({why}): metal may be on the part. Inspect the part; to weld "
                             f"layer {i} again from its start, resume with --reweld-aborted")
            if rec.state in ("started", "aborted"):
                self.store.event("reweld", f"layer {i} ({rec.state}) is welded again from its start", layer=i)
            if not self.daemon.alive():
                raise Paused(f"layer {i}: the daemon is gone (no liveliness token): not starting a job")
            dh_target, v, info = self.speeds(i, pl)
            written = self.write_job(i, pl, v)  # validated, or raises: nothing is sent
            self.store.write_job(i, dh_target, v, info, written.main, "".join(written.files.values()))
            # the jobs the interpass rule will run before the weld, when it knows them now (a fixed wait),
            # go over the same FTP login (each login and its exchanges cost ~25 ms on the twin)
            prepare = getattr(self.before_weld, "prepare", None)
            extra = prepare(i) if prepare is not None else None
            files = {**(extra.files if extra is not None else {}), **written.files}
            self.controller.upload(files)
            self._uploaded = files
            camera_job = getattr(written, "camera_job", None)
            if camera_job:
                # Before the daemon is armed: it takes the next job it sees running as the layer's.
                self._run_job(i, camera_job, written, "camera robot", watch_streams=False)
            if self.before_weld is not None:
                self.before_weld(i, self.run_extra_job)   # the interpass rule (arcloop.loop.interpass)
            self.daemon.begin_layer({"layer": i, "job": written.main,
                                     "segment_lines": [[name, line] for name, line in written.segment_lines],
                                     **pl.get("geometry", {})})
            self.store.mark_started(i)
            self.store.event("job_sent", f"job {written.main} started{' (dry run: arc off)' if self.dry_run else ''}",
                             layer=i)
            self._run_job(i, written.main, written, "weld" if not self.dry_run else "dry-run", watch_streams=True)
            if self.dry_run:
                self.store.mark_dry(i)
            else:
                state = self.twin.part_state() if self.twin is not None else None
                self.store.mark_welded(i, state)
            rec = self.store.layer(i)
            just_welded = True
        # welded before a restart: its heights may have died with the old daemon
        resumed_welded = rec.state in ("welded", "dry") and not just_welded
        if rec.state in ("welded", "dry"):
            msg = self.daemon.heights(i, self.s.heights_timeout_s if not resumed_welded else 2.0)
            n = len(pl["h_d"])
            if msg is not None:
                job = written.main if just_welded else self.store.layer(i).job_name
                reason = check_heights(msg, i, job, n)
                if reason is not None:
                    # A message that is not this layer's must not steer the next one: nothing is recorded,
                    # the layer stays welded and its heights are asked for again on resume.
                    self.bad_messages += 1
                    log.warning("layer %d: refused a heights message: %s", i, reason)
                    self.store.event("bad_message", f"heights refused: {reason}", layer=i)
                    raise Paused(f"layer {i}: the heights message was refused ({reason}): nothing was recorded; "
                                 f"check the daemon and the cell's network, then resume")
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
            miss = None if msg is None else msg.get("quality_median_mm")
            if not self.dry_run and not resumed_welded and miss is not None and miss > self.s.ray_miss_max_mm:
                # Checked first: it names the cause of the missing heights it makes. The quality gate follows
                # the chain's steady miss (docs/flame.md); one this large is a camera whose calibration
                # (hand-eye, intrinsics, clock) is off, and its heights are not to be trusted.
                why = (f"layer {i}: the camera's rays miss the torch axis by {miss:.1f} mm (median; limit "
                       f"{self.s.ray_miss_max_mm:g} mm): the camera calibration or its mount is off; check it "
                       f"(arcloop cell check), then resume")
                self.store.event("ray_miss", why, layer=i, data={"quality_median_mm": miss})
                raise Paused(why)
            if self.dry_run:
                pass   # nothing was welded: nothing to measure, nothing to guard
            elif resumed_welded and missing:
                # The build stopped between the weld and its heights: the layer is on the part and is
                # not welded again; its heights died with the old daemon.
                self.store.event("heights_lost", f"{missing} segments without heights after the restart", layer=i)
            elif missing > self.s.missing_fraction_max * n:
                why = (f"layer {i}: {missing} of {n} segments have no height (limit "
                       f"{self.s.missing_fraction_max:.0%}): check the camera and the daemon, then resume")
                raise Paused(why)
            return LayerOutcome(i, _rmse(e), missing, time.monotonic() - t0)
        return LayerOutcome(i, _rmse(self.store.heights(i)["error_mm"]), 0, 0.0)

    # ---- the stand-off before the next layer -------------------------------------------------
    def check_standoff(self, i: int) -> None:
        """Measured surface against the plan (every cell), then the twin's ground truth (recorded apart)."""
        if self.dry_run:
            return
        pl = self.plan.layer(i)
        heights = self.store.heights(i)["height_mm"]
        measured = measured_standoff(np.asarray(pl["h_d"], float), heights, self.safety)
        problems: list[str] = []
        if measured is not None and measured.past_limit:
            self.store.event("standoff", measured.message(i), layer=i, data=measured.as_dict())
            problems.append(measured.message(i))
        if self.twin is not None:
            flag = self.twin.standoff(i)
            if flag is not None:
                ctwd, limit = flag
                msg = (f"layer {i}: the twin's true torch-to-work distance {ctwd:.1f} mm is past its stand-off "
                       f"limit {limit:.1f} mm")
                self.store.event("standoff", msg, layer=i, data={"source": "twin", "ctwd_max_mm": ctwd,
                                                                   "limit_mm": limit})
                problems.append(msg)
        if problems and self.s.pause_on_standoff:
            raise Paused(problems[0] + ": inspect the part before the next layer; resume when it is safe "
                         "(or build with pause_on_standoff off to record and go on)")

    # ---- every way out of a layer stops the robot ------------------------------------------------
    def stop_robot(self, i: int, reason: str, verdict: JobVerdict | None = None) -> bool:
        """HOLD, then servo off; records a ``controller_stop`` event; aborts a started layer. True if the
        controller confirmed it stopped."""
        result = self.controller.stop()
        data = {"reason": reason, **result}
        if verdict is not None:
            data["verdict"] = verdict.as_dict()
            data["was_running"] = verdict.was_running
        confirmed = bool(result.get("confirmed"))
        self.store.event("controller_stop", f"HOLD and servo off ({'confirmed' if confirmed else 'NOT confirmed'})"
                         f": {reason}", layer=i, data=data)
        try:
            if self.store.layer(i).state == "started":
                state = None
                if self.twin is not None:
                    try:
                        state = self.twin.part_state()
                    except Exception as e:  # the twin may be what failed: the last saved part stays
                        log.warning("layer %d: no twin part state after the stop: %s", i, e)
                self.store.mark_aborted(i, reason, state)
        except KeyError:
            pass
        return confirmed

    def _paused(self, i: int, reason: str, verdict: JobVerdict | None = None) -> Paused:
        confirmed = self.stop_robot(i, reason, verdict)
        state = self.store.layer(i).state
        tail = "the robot was stopped (HOLD, servo off)" if confirmed else \
            "the controller did NOT confirm HOLD and servo off: stop the cell with the emergency stop"
        if state == "aborted":
            again = "resume re-welds it (twin)" if self.twin is not None else \
                "inspect the part; resume with --reweld-aborted to weld it again"
            tail += f"; layer {i} is recorded as aborted, {again}"
        msg = reason if reason.startswith(f"layer {i}") else f"layer {i}: {reason}"
        return Paused(f"{msg}; {tail}")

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

            self.controller.prepare()
            for i in range(start, end):
                try:
                    outcome = self.run_layer(i)
                    if self.on_layer_done:
                        self.on_layer_done(i)
                    self.check_standoff(i)
                except JobAborted as p:
                    raise self._pause_event(i, self._paused(i, str(p), p.verdict)) from None
                except Paused as p:
                    raise self._pause_event(i, self._paused(i, str(p))) from None
                except DaemonUnavailable as e:
                    raise self._pause_event(i, self._paused(i, f"layer {i}: {e}")) from None
                except Dx200Error as e:
                    raise self._pause_event(i, self._paused(i, f"layer {i}: the controller: {e}")) from None
                except KeyboardInterrupt:
                    raise self._pause_event(i, self._paused(i, f"layer {i}: stopped by a second Ctrl-C")) from None
                except BaseException as e:
                    self.stop_robot(i, f"layer {i}: {type(e).__name__}: {e}")
                    raise
                if self.progress:
                    self.progress(outcome, end)
                if self._stop_requested:
                    self.stop_robot(i, f"stopped by the user after layer {i}")
                    self.store.event("stop", f"stopped by the user after layer {i}", layer=i)
                    return "stopped"
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, old)
        return "complete" if self.store.first_incomplete_layer() is None else "partial"

    def _pause_event(self, i: int, p: Paused) -> Paused:
        self.store.event("pause", str(p), layer=i)
        return p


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
