"""One build, end to end, in four steps: prepare (plan and store, or resume them), open the cell,
run the layer loop, finish (statistics and the report).

``--cell twin`` starts everything itself on loopback (arcloop.loop.cells.LoopbackTwin); a cell YAML
joins a real controller and an already running daemon (RealCell). Either way the same sequencer,
control law, job writer and daemon link run the layers.
"""
from __future__ import annotations

import json
import sqlite3
import logging
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from arcloop.bus.keys import Keys
from arcloop.config import schema
from arcloop.config.process import ProcessConfig, load_process
from arcloop.daemon.link import DaemonLink
from arcloop.live.session import LiveOptions, LiveSession, build_info, layer_view
from arcloop.loop.cells import Cell, TwinOptions, open_cell
from arcloop.inform.writer import WriterConfig
from arcloop.loop.interpass import IrInterpass
from arcloop.loop.layers import PlanJobWriter, PlanLayers
from arcloop.loop.report import write_report
from arcloop.loop.sequencer import LayerOutcome, Paused, Sequencer
from arcloop.loop.settings import LoopSettings
from arcloop.loop.store import BuildStore
from arcloop.plan.plan import Plan
from arcloop.util.console import LayerProgress
from arcloop.util.paths import CONFIG_DIR, repo_path

log = logging.getLogger("arcloop.build")

MODELS = {"cold": CONFIG_DIR / "process" / "er4043_160ipm_cold.yaml",
          "hot": CONFIG_DIR / "process" / "er4043_160ipm_hot.yaml"}


@dataclass
class BuildOptions:
    """What ``arcloop build`` was asked (a resumed build takes them from its store instead)."""

    part: str
    out: Path
    cell: str = "twin"            #: "twin" or a cell YAML
    model: str = "hot"            #: cold | hot | PROC.yaml
    layers: int | None = None     #: stop after this many layers (a shortened part)
    #: command-line overrides of the loop settings (arcloop.loop.settings.LoopSettings field -> value;
    #: None or absent: not given, the process YAML's or the default applies)
    loop: dict[str, Any] = field(default_factory=dict)
    twin: TwinOptions = field(default_factory=TwinOptions)
    dry_run: bool = False         #: the jobs run with the arc off (commissioning); kept by a resume
    reweld_aborted: bool = False  #: this invocation only: weld an aborted layer again on a real cell
    #: this invocation only: the live view and recording (arcloop.live; the cell config's ``live`` section)
    live: LiveOptions = field(default_factory=LiveOptions)

    def to_dict(self) -> dict[str, Any]:
        return {"part": str(self.part), "cell": self.cell, "model": self.model, "layers": self.layers,
                "loop": dict(self.loop), "twin": dict(vars(self.twin)), "dry_run": self.dry_run}


@dataclass
class Prepared:
    """The plan, the store and the settings of a build, new or resumed."""

    plan: Plan
    plan_path: Path
    store: BuildStore
    process: ProcessConfig
    settings: LoopSettings


class Build:
    def __init__(self, opts: BuildOptions, resume: bool, json_output: bool = False) -> None:
        self.opts = opts
        self.resume = resume
        self.json_output = json_output   #: the outcome as one JSON object, no progress display
        self.live: LiveSession | None = None
        #: the last live view statistics (set when the live session closes)
        self.live_stats: dict[str, Any] | None = None

    # ---- 1. prepare ----------------------------------------------------------------------
    def prepare(self) -> Prepared:
        """A new build plans the part and creates the store; a resumed one reads both back."""
        o = self.opts
        store_path, plan_path = o.out / "build.sqlite", o.out / "plan.npz"
        if self.resume:
            store = BuildStore.open(store_path)
            saved = store.meta("options")
            o.part, o.cell, o.model, o.layers = saved["part"], saved["cell"], saved["model"], saved["layers"]
            o.loop = dict(saved["loop"])
            # a new seed: the resumed twin must not replay the noise of the layers already built
            o.twin = TwinOptions(**{**saved["twin"], "seed": int(saved["twin"]["seed"]) + 1})
            o.dry_run = bool(saved.get("dry_run", False))
            plan = Plan.load(plan_path)
            process = schema.from_mapping(ProcessConfig, store.meta("process"), "<build store>")
            saved_loop = dict(store.meta("loop_settings"))
            saved_loop.setdefault("controller", "lab")   # a build from before controllers ran the study's law
            settings = schema.from_mapping(LoopSettings, saved_loop, "<build store>")
            store.event("resume", f"resumed at layer {store.first_incomplete_layer()}")
            return Prepared(plan, plan_path, store, process, settings)
        from arcloop.config.part import load_part
        from arcloop.plan.planner import plan_part

        process = load_process(MODELS.get(o.model, Path(o.model)))
        settings = LoopSettings.resolve(process, o.loop, "arcloop build options")   # checked before planning
        plan = plan_part(load_part(o.part), process)
        problems = plan.problems(limit=5)
        if problems:
            raise Paused("the plan has unreachable points: " + "; ".join(problems))
        o.out.mkdir(parents=True, exist_ok=True)   # only once every option, the part and the plan hold
        plan.save(plan_path)
        store = BuildStore.create(store_path, {"part": str(o.part), "model_name": process.name, "mode": settings.mode,
                                               "options": o.to_dict(), "loop_settings": schema.to_dict(settings),
                                               "process": schema.to_dict(process)})
        n_layers = plan.n_layers if o.layers is None else min(o.layers, plan.n_layers)
        store.save_plan(plan.h_d[:n_layers], plan.dh_nom[:n_layers], plan.v_nom[:n_layers], plan.directions[:n_layers])
        r = np.hypot(np.asarray(plan.path_xy)[:, 0] - np.asarray(plan.axis_point_P)[0],
                     np.asarray(plan.axis_point_P)[2])
        store.set_meta("segment_radius_mm", r.tolist())
        store.event("start", f"build of {plan.part_name} ({settings.mode} loop, {process.name}"
                             f"{', dry run: arc off' if o.dry_run else ''})")
        return Prepared(plan, plan_path, store, process, settings)

    # ---- 2. open the cell ------------------------------------------------------------------
    def open_cell(self, p: Prepared) -> Cell:
        """The cell (twin or real), or Paused naming why it could not be opened: nothing was sent to the
        controller then, and the build resumes from its store once the cell answers."""
        from arcloop.daemon.process import DaemonError
        from arcloop.dx200.client import Dx200Error

        twin_state = p.store.twin_state()
        try:
            twin = replace(self.opts.twin, live=self.opts.live)
            return open_cell(self.opts.cell, self.opts.out / "run", p.plan_path,
                             twin_state[1] if twin_state else None, twin)
        except (Dx200Error, DaemonError, OSError, RuntimeError, ValueError) as e:
            log.debug("the cell could not be opened", exc_info=True)
            where = "the twin" if self.opts.cell == "twin" else f"the cell {self.opts.cell}"
            raise Paused(f"{where} could not be opened: {e}; nothing was sent to the controller "
                         f"(logs in {self.opts.out / 'run'})") from None

    # ---- 3. run the layers -----------------------------------------------------------------
    def run_layers(self, p: Prepared, cell: Cell) -> str:
        """The sequencer on the cell; returns its outcome (complete, stopped, partial) or raises Paused."""
        from arcloop import core

        keys = Keys(cell.config.cell)
        # The supervisor is visible on the cell: a liveliness token and build/status per layer.
        decls: list[Any] = [cell.session.liveliness().declare_token(keys.supervisor_alive)]
        status_pub = cell.session.declare_publisher(keys.build_status)
        decls.append(status_pub)
        daemon = DaemonLink(cell.session, keys)
        t_start = time.monotonic()
        bar: LayerProgress | None = None
        try:
            if not daemon.wait_alive(20.0):
                raise Paused(f"no daemon on {keys.daemon_alive}: start arcloopd for cell {cell.config.cell}")
            model = core.CellModel.from_urdf_file(str(repo_path(cell.config.urdf)))
            layers = PlanLayers(p.plan, p.store, core, model, p.store.planned_layers())
            bar = LayerProgress(layers.layers, force_plain=self.json_output)
            self._tell_live("build_started", lambda: build_info(p.plan, p.plan.part_name, p.settings.mode,
                                                                layers.layers, self.opts.out))
            if self.live is not None:
                try:
                    self.live.attach(cell.session, keys)
                except Exception as e:  # no cell streams in the view: the layers, status and events still go
                    log.warning("live view: the cell's streams are not subscribed: %s", e)

            def progress(outcome: LayerOutcome, end: int) -> None:
                bar(outcome, end)
                status = {"layer": outcome.layer, "planned_layers": layers.layers, "rmse_mm": outcome.rmse_mm,
                          "missing_segments": outcome.missing, "layer_wall_s": outcome.wall_s, "eta_s": bar.eta_s,
                          "mode": p.settings.mode}
                status_pub.put(json.dumps(status))
                self._tell_live("layer_done", lambda: layer_view(p.store, outcome.layer, outcome.rmse_mm,
                                                                 outcome.missing))
                self._tell_live("status", lambda: status)

            def after_layer(i: int) -> None:
                if bool(p.plan.is_base[i]) and not self.opts.dry_run:
                    calibrate_height_offset(p.store, p.plan, i)

            # the machine limits every written job is validated against: the cell's own URDF, read once when
            # the cell was opened (the client's upload check uses the same)
            writer = PlanJobWriter(p.plan, p.process, dry_run=self.opts.dry_run,
                                   config=WriterConfig(tool=cell.config.controller.tool, limits=cell.limits))
            rule = p.process.sequence.interpass
            interpass = (IrInterpass(rule, daemon.idle_intensity, writer.dwell_job, p.store)
                         if rule.rule == "ir" and not self.opts.dry_run else None)
            st = p.settings
            if st.mode == "closed" and st.controller == "arcloop" and st.interpass_wait_s > 0 and not self.opts.dry_run:
                from arcloop.control.wait import InterpassWait

                interpass = InterpassWait(st.interpass_wait_s, writer.dwell_job, p.store, then=interpass)
            seq = Sequencer(p.store, layers, cell.controller, daemon, p.settings, writer, twin=cell.twin,
                            progress=progress, on_layer_done=after_layer, safety=cell.config.safety,
                            dry_run=self.opts.dry_run, reweld_aborted=self.opts.reweld_aborted,
                            before_weld=interpass)
            outcome = seq.run()
            if outcome == "complete":
                try:
                    cell.controller.servo_off()
                    p.store.event("servo_off", "build complete: servo off")
                except Exception as e:  # the build is done; the servo stays on
                    log.warning("servo off after the build: %s", e)
            return outcome
        finally:
            if bar is not None:
                bar.close()
            self._record_statistics(p.store, daemon, cell, time.monotonic() - t_start)
            daemon.close()
            for d in decls:
                try:
                    d.undeclare()
                except Exception:
                    pass

    @staticmethod
    def _record_statistics(store: BuildStore, daemon: DaemonLink, cell: Cell, wall_s: float) -> None:
        store.set_meta("wall_s", float(store.meta("wall_s", 0.0)) + wall_s)
        try:
            st = daemon.status()
            store.set_meta("frames_processed", int(st.get("measurement", {}).get("frames_processed", 0))
                           + int(store.meta("frames_processed", 0)))
            store.set_meta("daemon_stats", st.get("measurement"))
        except Exception as e:  # the daemon may be the reason we stop
            log.warning("no final daemon statistics: %s", e)
        if cell.twin is not None:
            try:
                tst = cell.twin.status()
                store.set_meta("twin_status", tst)
                # over every session of the build (a resumed twin's controller clock starts again at 0)
                sim_s = float(store.meta("sim_s", 0.0)) + float(tst["sim_time_s"])
                store.set_meta("sim_s", sim_s)
                # the speed-up counts the controller's arc-on and motion time (docs/results.md, "The demo"):
                # a dwell (TIMER with the arc off) runs as fast as the host allows and is not counted
                active_s = float(store.meta("motion_arc_s", 0.0)) + float(tst.get("motion_arc_time_s", 0.0))
                store.set_meta("motion_arc_s", active_s)
                total_wall = float(store.meta("wall_s", 0.0))
                store.set_meta("speedup_over_real_time", active_s / total_wall if total_wall > 0 else None)
            except Exception as e:
                log.warning("no final twin status: %s", e)

    # ---- 4. finish -------------------------------------------------------------------------
    def finish(self, p: Prepared, outcome: str) -> int:
        summary = write_report(self.opts.out)
        p.store.close()
        result = {"outcome": outcome, "out": str(self.opts.out), "layers": summary["completed_layers"],
                  "planned_layers": summary["planned_layers"], "final_rmse_mm": summary["final_rmse_mm"],
                  "max_rmse_mm": summary["max_rmse_mm"], "true_final_rmse_mm": summary["true_final_rmse_mm"],
                  "true_max_rmse_mm": summary["true_max_rmse_mm"], "jobs_sent": summary["jobs_sent"],
                  "speedup_over_real_time": summary.get("speedup_over_real_time"),
                  "recording": (self.live_stats or {}).get("recording")}
        if self.json_output:
            print(json.dumps(result))
        else:
            from arcloop.util.console import print_summary

            print_summary(f"build {outcome}", result)
        return 0 if outcome in ("complete", "stopped") else 1

    def disk_full(self, p: Prepared, e: BaseException) -> int:
        """The build folder's disk is full: a pause (exit 3), recorded if the store can still take it."""
        why = (f"the disk of {self.opts.out} is full ({e}): the robot was stopped (HOLD, servo off); free space, "
               f"then resume")
        print(f"\narcloop build: paused: {why}\n  to go on once there is space: arcloop build --resume "
              f"{self.opts.out}", file=sys.stderr)
        try:
            p.store.event("pause", why)
        except Exception:  # noqa: BLE001 - a full disk may refuse even this; the message above says it
            pass
        try:
            p.store.close()
        except Exception:  # noqa: BLE001
            pass
        return 3

    def paused(self, p: Prepared, why: Paused) -> int:
        print(f"\narcloop build: paused: {why}\n  to go on once it is safe: arcloop build --resume {self.opts.out}",
              file=sys.stderr)
        if not p.store.events("pause"):
            p.store.event("pause", str(why))
        write_report(self.opts.out)
        p.store.close()
        return 3

    # ---- the live view and the recording (arcloop.live) --------------------------------------
    def start_live(self, p: Prepared, cell: Cell) -> None:
        """The live server and DIR/build.mcap, fed the store's events from here on. One that cannot start (the
        recording cannot be opened) is a warning: the build runs without it."""
        try:
            self.live = LiveSession.start(self.opts.out, cell.config.live, self.opts.live,
                                          name=f"arcloop {cell.config.cell}")
        except Exception as e:
            log.warning("no live view and no recording for this build: %s", e)
            print(f"arcloop build: warning: no live view and no recording: {e}", file=sys.stderr)
            self.live = None
            return
        p.store.on_event = self.live.observer.event

    def _tell_live(self, hook: str, make: Any) -> None:
        """Hands ``make()`` to the live view's ``hook``. Building the data runs here, on the build thread, so a
        failure in it is caught and logged: the live view never costs the build a layer."""
        if self.live is None:
            return
        try:
            getattr(self.live.observer, hook)(make())
        except Exception as e:
            log.warning("live view %s: %s", hook, e)

    def stop_live(self, p: Prepared, outcome: str) -> None:
        if self.live is None:
            return
        live_session, self.live = self.live, None
        p.store.on_event = None
        try:
            live_session.observer.build_finished(outcome)
            self.live_stats = live_session.close()
        except Exception as e:  # the build's results are in the store; the view is extra
            log.warning("the live view did not close cleanly: %s", e)
            return
        st = self.live_stats
        live = st.get("live") or {}
        log.info("live view: %d frames sent, %d calls dropped, %d errors; recording %s (%.1f MB)",
                 live.get("frames_sent", 0), live.get("dropped", 0) + (st.get("record") or {}).get("dropped", 0),
                 st.get("observer_errors", 0) + live.get("errors", 0) + (st.get("record") or {}).get("errors", 0),
                 st.get("recording"), st.get("recording_bytes", 0) / 1e6)
        log.debug("live view statistics: %s", json.dumps(st))
        try:
            p.store.set_meta("live_view", self.live_stats)
        except Exception as e:  # the store may be what failed
            log.warning("live view statistics not recorded: %s", e)

    def run(self) -> int:
        """prepare -> open the cell -> run the layers -> finish. 0 done, 3 paused, 1 partial."""
        p = self.prepare()
        if self.resume and p.store.first_incomplete_layer() is None:
            # a finished build: nothing to weld, no cell to open; its figures stay as they were
            log.info("%s: every layer is built already; nothing to resume", self.opts.out)
            return self.finish(p, "complete")
        cell: Cell | None = None
        outcome = "failed"
        try:
            cell = self.open_cell(p)
            self.start_live(p, cell)
            outcome = self.run_layers(p, cell)
        except (sqlite3.OperationalError, OSError) as e:
            if not _disk_full(e):
                raise
            # the sequencer stopped the robot on the way out (HOLD, servo off); the store has every step
            # committed before the failed one
            self.stop_live(p, "paused")
            if cell is not None:
                cell.close()
                cell = None
            return self.disk_full(p, e)
        except Paused as why:
            self.stop_live(p, "paused")
            if cell is not None:
                cell.close()
                cell = None
            return self.paused(p, why)
        finally:
            self.stop_live(p, outcome)
            if cell is not None:
                cell.close()
        return self.finish(p, outcome)


def _disk_full(e: BaseException) -> bool:
    """SQLite's "database or disk is full" or an ENOSPC / EDQUOT write."""
    import errno

    if isinstance(e, sqlite3.OperationalError):
        return "full" in str(e).lower()
    return isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)


def calibrate_height_offset(store: BuildStore, plan: Plan, i: int) -> None:
    """The height offset, once, on the base layer (arcloop.core.calibrate_height_offset: the median of
    measured - planned over its measured segments, at least 3)."""
    from arcloop import core

    cal = core.calibrate_height_offset(store.heights(i)["height_mm"], np.asarray(plan.h_d[i], float))
    if not cal.ok:
        store.event("calibration", "base layer: too few heights to calibrate the height offset; using 0", layer=i)
        return
    store.set_meta("height_offset_mm", cal.offset_mm)
    store.shift_heights(i, -cal.offset_mm)  # the base layer's own heights, calibrated too
    store.event("calibration", f"height offset {cal.offset_mm:.3f} mm from the base layer", layer=i,
                data={"offset_mm": cal.offset_mm, "segments": cal.segments})
