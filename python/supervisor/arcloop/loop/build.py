"""One build, end to end: plan, start (or join) the cell, run the layer loop, record, report.

``--cell twin`` starts everything itself on loopback (the daemon, and the twin cell: DX200
emulator, plant, IR camera) on free ports and stops it at the end; a cell YAML points at a real
controller and an already running daemon. Every process started here dies with the supervisor
(PR_SET_PDEATHSIG), so a killed supervisor never leaves a twin welding on its own.
"""
from __future__ import annotations

import json
import logging
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from arcloop.config import schema
from arcloop.loop.store import BuildStore
from arcloop.bus.session import Keys, open_session
from arcloop.config.cell import CellConfig, load_cell_config
from arcloop.daemon.link import DaemonLink
from arcloop.daemon.process import DaemonProcess, die_with_parent
from arcloop.util.netutil import free_tcp_port, free_udp_port
from arcloop.util.paths import CONFIG_DIR, repo_path
from arcloop.util.atomic import write_bytes as atomic_write_bytes
from arcloop.loop.report import write_report
from arcloop.loop.sequencer import LoopSettings, Paused, ProgressBar, Sequencer

log = logging.getLogger("arcloop.build")

MODELS = {"cold": CONFIG_DIR / "process" / "er4043_160ipm_cold.yaml",
          "hot": CONFIG_DIR / "process" / "er4043_160ipm_hot.yaml"}


@dataclass
class BuildOptions:
    part: str
    cell: str                 # "twin" or a cell YAML
    mode: str                 # open | closed
    model: str                # cold | hot | PROC.yaml
    out: Path
    layers: int | None = None     # stop after this many layers (a shortened part)
    beta: float = 0.11
    v_min: float = 3.0
    v_max: float = 17.0
    time_scale: float = 20.0
    fps: float = 30.0
    seed: int = 0
    missing_fraction_max: float = 0.25
    pause_on_standoff: bool = True


class PlanLayers:
    """The sequencer's view of the plan (one dict per layer), with the daemon's geometry."""

    def __init__(self, plan: Any, store: BuildStore, core: Any, model: Any) -> None:
        self.plan = plan
        self.store = store
        self.layers = plan.n_layers
        X_WS0 = core.forward_kinematics(model, "d500b", np.asarray(plan.q_pos[0, 0], float))
        self.X_SP = np.linalg.inv(X_WS0) @ np.asarray(plan.X_WP[0], float)

    def layer(self, i: int) -> dict:
        p = self.plan
        offset = float(self.store.meta("height_offset_mm", 0.0))
        return {"h_d": p.h_d[i], "dh_nom": p.dh_nom[i], "v_nom": p.v_nom[i], "direction": int(p.directions[i]),
                "is_base": bool(p.is_base[i]),
                "geometry": {"axis_point_mm": np.asarray(p.axis_point_P, float).tolist(),
                             "axis_dir": np.asarray(p.axis_dir_P, float).tolist(),
                             "layer_angle_rad": float(p.layer_angle_rad),
                             "base_thickness_mm": float(p.base_thickness_mm),
                             "X_SP": self.X_SP.tolist(), "height_offset_mm": offset}}


class ControllerLink:
    """The sequencer's controller: upload the layer's jobs, start the main one, wait for its end."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def upload(self, files: dict[str, str]) -> None:
        for name, text in files.items():
            self.client.upload_job(name, text, replace=True)

    def run_job(self, name: str, timeout_s: float) -> None:
        c = self.client
        c.svon(True)
        c.start(name)  # the controller is RUNNING when START answers
        c.wait_until(lambda s: not s.running, timeout_s=timeout_s, period_s=0.05)


class TwinLink:
    """The sequencer's view of the twin: the part's state and stand-off flags (over Zenoh)."""

    def __init__(self, session: Any, keys: Keys) -> None:
        self.session = session
        self.keys = keys

    def _get(self, key: str) -> bytes:
        errors = []
        for reply in self.session.get(key, timeout=10.0):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            errors.append(reply.err.payload.to_bytes().decode(errors="replace"))
        # The daemon is the cell's router: when it is gone the twin cannot be reached either.
        raise Paused(f"the twin did not answer {key} ({'; '.join(errors) or 'no reply'}): "
                     f"is the daemon (the cell's Zenoh router) gone?")

    def part_state(self) -> bytes:
        return self._get(f"{self.keys.root}/twin/state")

    def status(self) -> dict:
        return json.loads(self._get(f"{self.keys.root}/twin/status"))

    def standoff_flag(self, layer: int) -> str | None:
        st = self.status()
        ctwd = st["standoff_flags"].get(str(layer))
        if ctwd is None:
            return None
        return (f"layer {layer}: torch-to-work distance {ctwd:.1f} mm is past the stand-off limit "
                f"{st['standoff_limit_mm']:.1f} mm (the weld leaves the shielding gas): stopped")


def _write_yaml(path: Path, data: dict) -> None:
    atomic_write_bytes(path, yaml.safe_dump(data, sort_keys=False).encode())


class Build:
    def __init__(self, opts: BuildOptions, resume: bool) -> None:
        self.opts = opts
        self.resume = resume
        self.session = None
        self.daemon_proc: DaemonProcess | None = None
        self.twin_proc: subprocess.Popen | None = None

    # ---- cell -------------------------------------------------------------------------------
    def _start_twin_cell(self, run: Path, plan_path: Path, state: bytes | None) -> tuple[CellConfig, Any]:
        base = load_cell_config(CONFIG_DIR / "cell.yaml")
        port, udp = free_tcp_port(), free_udp_port()
        data = schema.to_dict(base)
        # The daemon is the cell's Zenoh router: the supervisor and the twin are its clients, so
        # everything routes through it (and any other client on the machine can join the cell).
        data["zenoh"] = {"mode": "router", "listen": [f"tcp/127.0.0.1:{port}"], "connect": [],
                         "multicast_scouting": False, "retry_max_ms": 1000}
        data["controller"].update({"kind": "twin", "state_host": "127.0.0.1", "state_port": udp})
        data["urdf"] = str(repo_path(base.urdf))
        run.mkdir(parents=True, exist_ok=True)
        daemon_cfg = run / "daemon_cell.yaml"
        _write_yaml(daemon_cfg, data)
        client = dict(data, zenoh={"mode": "peer", "connect": [f"tcp/127.0.0.1:{port}"], "listen": [],
                                   "multicast_scouting": False, "retry_max_ms": 1000})
        cfg = schema.from_mapping(CellConfig, client, "<twin cell>")
        self.session = open_session(cfg)
        self.daemon_proc = DaemonProcess(daemon_cfg, cfg.cell, self.session, stderr_path=run / "arcloopd.log")
        self.daemon_proc.start()
        state_file = None
        if state is not None:
            state_file = run / "twin_state_restore.npz"
            atomic_write_bytes(state_file, state)
        cmd = [sys.executable, "-m", "arcloop", "twin", "--log-level", "warning", "--config", str(daemon_cfg), "run",
               "--plan", str(plan_path), "--connect", f"tcp/127.0.0.1:{port}",
               "--state-to", f"127.0.0.1:{udp}", "--time-scale", str(self.opts.time_scale),
               "--fps", str(self.opts.fps), "--seed", str(self.opts.seed)]
        if state_file is not None:
            cmd += ["--state", str(state_file)]
        self.twin_log = open(run / "twin.log", "a")
        self.twin_proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                          stderr=self.twin_log, text=True, preexec_fn=die_with_parent,
                                          start_new_session=True)
        line = self.twin_proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the twin cell did not start (see {run / 'twin.log'})")
        ready = json.loads(line)
        from arcloop.dx200.client import Dx200Client

        self.client = Dx200Client(host="127.0.0.1", command_port=ready["command_port"], ftp_port=ready["ftp_port"],
                                  timeout_s=10.0)
        self.client.connect()
        return cfg, TwinLink(self.session, Keys(cfg.cell))

    def _join_real_cell(self) -> tuple[CellConfig, None]:
        cfg = load_cell_config(self.opts.cell)
        self.session = open_session(cfg)
        from arcloop.dx200.client import Dx200Client

        self.client = Dx200Client.from_config(cfg.controller)
        self.client.connect()
        return cfg, None

    def stop_cell(self) -> None:
        for d in getattr(self, "_decls", []):
            try:
                d.undeclare()
            except Exception:
                pass
        self._decls = []
        try:
            if getattr(self, "client", None):
                self.client.close()
        except Exception:
            pass
        if self.twin_proc is not None and self.twin_proc.poll() is None:
            self.twin_proc.terminate()
            try:
                self.twin_proc.wait(10)
            except subprocess.TimeoutExpired:
                self.twin_proc.kill()
        if self.daemon_proc is not None:
            self.daemon_proc.stop()
        if self.session is not None:
            self.session.close()
            self.session = None

    # ---- the build --------------------------------------------------------------------------
    def run(self) -> int:
        from arcloop import core
        from arcloop.inform.from_plan import layer_job_from_plan
        from arcloop.inform.writer import JobWriteError, write_layer_job
        from arcloop.plan.planner import Plan, load_part, plan_part
        from arcloop.config.process import ProcessConfig, load_process

        o = self.opts
        out = o.out
        out.mkdir(parents=True, exist_ok=True)
        store_path = out / "build.sqlite"
        plan_path = out / "plan.npz"
        if self.resume:
            store = BuildStore.open(store_path)
            saved = store.meta("options")
            o.part, o.cell, o.mode, o.model = saved["part"], saved["cell"], saved["mode"], saved["model"]
            o.layers, o.beta, o.v_min, o.v_max = saved["layers"], saved["beta"], saved["v_min"], saved["v_max"]
            o.time_scale, o.fps, o.seed = saved["time_scale"], saved["fps"], saved["seed"] + 1
            o.pause_on_standoff = saved.get("pause_on_standoff", True)
            plan = Plan.load(plan_path)
            store.event("resume", f"resumed at layer {store.first_incomplete_layer()}")
        else:
            process_path = MODELS.get(o.model, Path(o.model))
            process = load_process(process_path)
            plan = plan_part(load_part(o.part), process)
            problems = plan.problems(limit=5)
            if problems:
                raise Paused("the plan has unreachable points: " + "; ".join(problems))
            plan.save(plan_path)
            store = BuildStore.create(store_path, {"part": str(o.part), "model_name": process.name, "mode": o.mode,
                                                   "options": {**{k: (str(v) if isinstance(v, Path) else v)
                                                                  for k, v in vars(o).items()}},
                                                   "process": schema.to_dict(process)})
            n_layers = plan.n_layers if o.layers is None else min(o.layers, plan.n_layers)
            store.save_plan(plan.h_d[:n_layers], plan.dh_nom[:n_layers], plan.v_nom[:n_layers],
                            plan.directions[:n_layers])
            r = np.hypot(np.asarray(plan.path_xy)[:, 0] - np.asarray(plan.axis_point_P)[0],
                         np.asarray(plan.axis_point_P)[2])
            store.set_meta("segment_radius_mm", r.tolist())
            store.event("start", f"build of {plan.part_name} ({o.mode} loop, {process.name})")
        process = schema.from_mapping(ProcessConfig, store.meta("process"), "<build store>")
        t_start = time.monotonic()
        twin_state = store.twin_state()
        try:
            if o.cell == "twin":
                cfg, twin = self._start_twin_cell(out / "run", plan_path, twin_state[1] if twin_state else None)
            else:
                cfg, twin = self._join_real_cell()
            keys = Keys(cfg.cell)
            # The supervisor is visible on the cell: a liveliness token and build/status per layer.
            self._decls = [self.session.liveliness().declare_token(keys.alive("supervisor"))]
            status_pub = self.session.declare_publisher(keys.build_status)
            self._decls.append(status_pub)
            daemon = DaemonLink(self.session, keys)
            if not daemon.wait_alive(20.0):
                raise Paused(f"no daemon on {keys.alive('daemon')}: start arcloopd for cell {cfg.cell}")
            model = core.CellModel.from_urdf_file(str(repo_path(cfg.urdf)))
            layers = PlanLayers(plan, store, core, model)
            layers.layers = store.planned_layers()
            settings = LoopSettings(mode=o.mode, a=process.a, b=process.b, v_min=o.v_min, v_max=o.v_max, beta=o.beta,
                                    missing_fraction_max=o.missing_fraction_max,
                                    pause_on_standoff=o.pause_on_standoff)

            def write_job(i: int, pl: dict, v: np.ndarray):
                try:
                    written = write_layer_job(layer_job_from_plan(plan, i, speeds=v))
                except JobWriteError as e:
                    raise Paused(f"layer {i}: the job does not validate, nothing was sent: {e}") from None
                # segment_lines come in driving order: give the daemon path order.
                _, si = plan.traversal(i)
                path_lines: list[Any] = [None] * plan.n_segments
                for k, entry in enumerate(written.segment_lines):
                    path_lines[int(si[k])] = entry
                written.segment_lines = path_lines
                return written

            def after_layer(i: int) -> None:
                if bool(plan.is_base[i]):
                    self._calibrate_offset(store, plan, i)

            bar = ProgressBar(layers.layers)

            def progress(outcome, end: int) -> None:
                bar(outcome, end)
                status_pub.put(json.dumps({"layer": outcome.layer, "planned_layers": layers.layers,
                                           "rmse_mm": outcome.rmse_mm, "missing_segments": outcome.missing,
                                           "layer_wall_s": outcome.wall_s, "eta_s": bar.eta_s, "mode": o.mode}))

            seq = Sequencer(store, layers, ControllerLink(self.client), daemon, settings, write_job, twin=twin,
                            progress=progress, on_layer_done=after_layer)
            try:
                outcome = seq.run()
            finally:
                store.set_meta("wall_s", float(store.meta("wall_s", 0.0)) + time.monotonic() - t_start)
                try:
                    st = daemon.status()
                    store.set_meta("frames_processed", int(st.get("measurement", {}).get("frames_processed", 0))
                                   + int(store.meta("frames_processed", 0)))
                    store.set_meta("daemon_stats", st.get("measurement"))
                except Exception as e:  # the daemon may be the reason we stop
                    log.warning("no final daemon statistics: %s", e)
                if twin is not None:
                    try:
                        tst = twin.status()
                        sim = float(tst["sim_time_s"])
                        wall = time.monotonic() - t_start
                        store.set_meta("twin_status", tst)
                        store.set_meta("speedup_over_real_time", sim / wall if wall > 0 else None)
                    except Exception as e:
                        log.warning("no final twin status: %s", e)
                daemon.close()
        except Paused as p:
            print(f"\narcloop build: paused: {p}", file=sys.stderr)
            if not store.events("pause"):
                store.event("pause", str(p))
            self.stop_cell()
            write_report(out)
            store.close()
            return 3
        finally:
            self.stop_cell()
        summary = write_report(out)
        store.close()
        print(json.dumps({"outcome": outcome, "out": str(out), "layers": summary["completed_layers"],
                          "planned_layers": summary["planned_layers"], "final_rmse_mm": summary["final_rmse_mm"],
                          "max_rmse_mm": summary["max_rmse_mm"], "jobs_sent": summary["jobs_sent"],
                          "speedup_over_real_time": summary.get("speedup_over_real_time")}))
        return 0 if outcome in ("complete", "stopped") else 1

    @staticmethod
    def _calibrate_offset(store: BuildStore, plan: Any, i: int) -> None:
        """The height offset, once, on the base layer: median(measured - planned) of its segments."""
        h = store.heights(i)["height_mm"]
        good = np.isfinite(h)
        if good.sum() < 3:
            store.event("calibration", "base layer: too few heights to calibrate the height offset; using 0", layer=i)
            return
        offset = float(np.median(h[good] - np.asarray(plan.h_d[i])[good]))
        store.set_meta("height_offset_mm", offset)
        store.shift_heights(i, -offset)  # the base layer's own heights, calibrated too
        store.event("calibration", f"height offset {offset:.3f} mm from the base layer", layer=i,
                    data={"offset_mm": offset, "segments": int(good.sum())})
