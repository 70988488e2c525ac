"""The twin cell: the DX200 emulator, the deposition plant and the IR camera in one process.

What a real cell does, the twin does through the same boundaries:

- the controller is :class:`~arcloop.twin.dx200.emulator.Dx200Emulator` (FTP, port-80 commands,
  the UDP state stream to the daemon);
- when a layer job switches the arc on, the plant deposits the layer at the job's own ``V=``
  speeds (read back from the uploaded job, never from the supervisor), in its driving direction,
  on the part as it is (its surface, its heat);
- while the arc burns, the camera renders frames of the arc where the kinematics put it: on the
  torch axis, at the height the plant's surface has under the torch, seen from the camera robot's
  pose through the camera model of the cell config; frames go out on ``arcloop/<cell>/camera/frame``
  stamped with the emulator's controller clock (the clock of the state stream).

The part persists: ``arcloop/<cell>/twin/state`` answers with the plant's state (npz bytes), which the
supervisor keeps in the build store; a resumed build restarts the twin from it. ``twin/status``
answers JSON (layers deposited, hotness, stand-off flags).
"""
from __future__ import annotations

import json
import logging
import math
import re
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from arcloop.bus.keys import Keys
from arcloop.config.cell import CellConfig
from arcloop.util.paths import repo_path
from arcloop.twin.dx200.emulator import ArcEvent, Dx200Emulator
from arcloop.twin.calibrate import INTERLAYER_S
from arcloop.twin.plant import Plant, PlantParams
from arcloop.twin.renderer import Renderer, RendererConfig, Scene

log = logging.getLogger("arcloop.twin.cell")

_LAYER_IN_NAME = re.compile(r"_L(\d+)(?:_\d\d)?$")


def layer_of_job(name: str) -> int | None:
    """The layer number in a job name ``<PART>_L<nnn>`` (parts ``_L<nnn>_01``), else None."""
    m = _LAYER_IN_NAME.search(name.upper())
    return int(m.group(1)) if m else None


@dataclass
class TwinSettings:
    time_scale: float = 20.0        # controller seconds per wall second
    fps: float = 30.0               # camera frames per controller second
    arc_offset_mm: float = 1.5      # the arc's bright centre above the surface (removed by calibration)
    seed: int = 0
    render_idle: bool = False       # render frames while no job runs (a real camera always streams)


class TwinCell:
    def __init__(self, cfg: CellConfig, plan: Any, params: PlantParams, session: Any,
                 state_to: tuple[str, int] | None, settings: TwinSettings, state_file: Path | None = None) -> None:
        from arcloop import core

        self.cfg = cfg
        self.plan = plan
        self.s = settings
        self.keys = Keys(cfg.cell)
        self.session = session
        self.model = core.CellModel.from_urdf_file(str(repo_path(cfg.urdf)))
        cam = cfg.camera
        self.camera = core.CameraModel(fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy, distortion=cam.distortion,
                                       width=cam.width, height=cam.height, X_FC=np.array(cam.hand_eye_matrix()))
        self.X_FC = np.array(cam.hand_eye_matrix())
        self._core = core
        n = plan.n_segments
        pts = np.asarray(plan.path_xy, float)
        seg_len = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
        if state_file is not None and Path(state_file).is_file():
            self.plant = Plant.load(state_file, params)
            log.info("twin part restored from %s: %d layers deposited", state_file, self.plant.layers)
        else:
            self.plant = Plant(params, n, seg_len, seed=settings.seed)
        # The part frame on the table (the plan's placement), from the first layer's pose.
        X_WS0 = core.forward_kinematics(self.model, "d500b", np.asarray(plan.q_pos[0, 0], float))
        self.X_SP = np.linalg.inv(X_WS0) @ np.asarray(plan.X_WP[0], float)
        self.camera_q = self._camera_joints()
        self.emu = Dx200Emulator(host="127.0.0.1", state_to=state_to, time_scale=settings.time_scale)
        self.emu.set_robot2(self.camera_q[0])
        # Controller time stands still between jobs: the part cools by the arc-off time of the jobs
        # themselves, at least INTERLAYER_S (the torch return the plant was calibrated with).
        self.emu.idle_clock = False
        self.emu.on_arc(self._on_arc)
        self.renderer = Renderer(RendererConfig(width=cam.width, height=cam.height, fps=settings.fps),
                                 projector=self._project, seed=settings.seed)
        self._lock = threading.Lock()
        self._layer: int | None = None           # layer being welded
        self._line_to_segment: dict[int, int] = {}
        self._render_heights: np.ndarray | None = None
        self._last_arc_off: float | None = None
        self.flags: dict[int, float] = {}        # layer -> max CTWD (mm) when past the stand-off limit
        self.frames_sent = 0
        self.frames_dropped = 0
        self._stop = threading.Event()
        self._clock = threading.Condition()
        self._target = 0.0            # controller time the emulator wants to reach
        self._next_frame_t = 0.0      # controller time of the next frame
        self.camera_stalls = 0
        self._thread: threading.Thread | None = None
        self._decls: list[Any] = []
        self._pub = None

    # ---- geometry --------------------------------------------------------------------------------
    def _camera_joints(self) -> np.ndarray:
        """MA1440 joints per layer: the plan's when it has them, else aimed here (500 mm, 15 deg down)."""
        q = getattr(self.plan, "q_camera", None)
        if q is not None and np.all(np.isfinite(q)) and np.any(q != 0):
            return np.asarray(q, float)
        core = self._core
        out = np.zeros((self.plan.n_layers, 6))
        seed = np.array([0.48, 0.50, -1.24, 0.0, 1.48, 0.0])
        base = np.asarray(self.model.X_WB("ma1440"))[:3, 3]
        for i in range(self.plan.n_layers):
            X_WP = np.asarray(self.plan.X_WP[i], float)
            centre = (X_WP @ np.append(np.asarray(self.plan.p_P[i], float).mean(axis=0), 1.0))[:3]
            h = centre - base
            h[2] = 0
            h /= np.linalg.norm(h)
            down = math.radians(15.0)
            view = math.cos(down) * h - math.sin(down) * np.array([0, 0, 1.0])
            y = -np.array([0, 0, 1.0]) - np.dot(-np.array([0, 0, 1.0]), view) * view
            y /= np.linalg.norm(y)
            X_WC = np.eye(4)
            X_WC[:3, :3] = np.c_[np.cross(y, view), y, view]
            X_WC[:3, 3] = centre - 500.0 * view
            X_WF = X_WC @ np.linalg.inv(self.X_FC)
            qc, info = core.inverse_kinematics(self.model, "ma1440", X_WF, seed, frame="flange")
            if info["status"] != "solved":
                raise RuntimeError(f"twin: no camera-robot pose for layer {i}: {info['status']}")
            out[i] = np.asarray(qc).ravel()
            seed = out[i]
        return out

    def _project(self, p_C: np.ndarray) -> np.ndarray:
        out = np.full((len(p_C), 2), np.nan)
        for k, p in enumerate(np.atleast_2d(p_C)):
            uv = self.camera.project(np.asarray(p, float))
            if uv is not None:
                out[k] = uv
        return out

    def _flame_point_W(self, X_WT: np.ndarray, X_WP: np.ndarray, height: float) -> np.ndarray:
        """The point on the torch axis whose flattened height is `height` (Newton on the axis)."""
        p_T, z_T = X_WT[:3, 3], X_WT[:3, 2]
        X_PW = np.linalg.inv(X_WP)

        def f(s: float) -> float:
            p = X_PW @ np.append(p_T + s * z_T, 1.0)
            return float(self.plan.flatten_height(p[:3])) - height  # the planner's convention

        s = 0.0
        for _ in range(8):
            r = f(s)
            if abs(r) < 1e-6:
                break
            d = (f(s + 1e-3) - f(s - 1e-3)) / 2e-3
            if abs(d) < 1e-9:
                break
            s -= r / d
        return p_T + s * z_T

    # ---- the plant, driven by the arc ------------------------------------------------------------
    def _on_arc(self, ev: ArcEvent) -> None:
        if ev.on:
            self._arc_on(ev)
        else:
            with self._lock:
                self._last_arc_off = ev.time_s

    def _arc_on(self, ev: ArcEvent) -> None:
        layer = layer_of_job(ev.job)
        plan = self.plan
        if layer is None or not (0 <= layer < plan.n_layers):
            log.warning("arc on in job %s: not a layer job of this plan; nothing deposited", ev.job)
            return
        job = self.emu.job(ev.job)  # the job as uploaded and validated by the controller
        pi, si = plan.traversal(layer)
        speeds, lines = [], []
        seen_arcon = False
        for inst in job.instructions:
            if inst.op == "ARCON":
                seen_arcon = True
            elif seen_arcon and inst.motion is not None and inst.op in ("MOVL", "SMOVL"):
                speeds.append(inst.motion.speed)
                lines.append(inst.index)
            elif inst.op == "ARCOF":
                break
        n = plan.n_segments
        if len(speeds) != n:
            log.warning("job %s has %d welding moves, the plan %d segments: nothing deposited", ev.job, len(speeds), n)
            return
        v_path = np.empty(n)
        v_path[si] = speeds
        direction = int(plan.directions[layer])
        with self._lock:
            if self._last_arc_off is not None:
                self.plant.cool(max(INTERLAYER_S, ev.time_s - self._last_arc_off))
            if bool(plan.is_base[layer]):
                # The base layer is welded at its own (higher) feed rate: its thickness is the plan's.
                self.plant.set_surface(np.full(n, float(plan.h_d[layer].mean())) +
                                       0.05 * self.plant.rng.standard_normal(n))
                self.plant.history.append(self.plant.segment_heights())
                self.plant.flags.append(False)
            else:
                planned = np.asarray(plan.h_d[layer - 1], float) if layer > 0 else None
                res = self.plant.deposit_layer(v_path, direction, planned_surface_mm=planned)
                if res.flagged:
                    self.flags[layer] = float(np.max(res.ctwd_mm))
            self._render_heights = self.plant.measure(direction=direction)
            self._line_to_segment = {line: int(si[k]) for k, line in enumerate(lines)}
            self._layer = layer
        # The camera robot looks at this layer (a real cell moves it with its own job between layers).
        self.emu.set_robot2(self.camera_q[layer])
        log.debug("layer %d: deposited at %.1f..%.1f mm/s", layer, min(speeds), max(speeds))

    # ---- the camera -------------------------------------------------------------------------------
    def _scene(self) -> Scene | None:
        core = self._core
        snap = self.emu.snapshot()
        t, running, arc, line = snap.time_s, snap.running, snap.arc_on, snap.line
        rq, sq, cq = snap.robot_q, snap.station_q, snap.robot2_q
        if not running and not self.s.render_idle:
            return None
        with self._lock:
            layer = self._layer
            heights = self._render_heights
            seg = self._line_to_segment.get(line)
        X_WT = core.forward_kinematics(self.model, "ma2010", rq)
        X_WP = core.forward_kinematics(self.model, "d500b", sq) @ self.X_SP
        X_WC = core.forward_kinematics(self.model, "ma1440", cq, frame="flange") @ self.X_FC
        if arc and heights is not None and seg is not None:
            p_W = self._flame_point_W(X_WT, X_WP, float(heights[seg]) + self.s.arc_offset_mm)
        else:
            p_W = X_WT[:3, 3]
            arc = arc and seg is not None
        p_C = (np.linalg.inv(X_WC) @ np.append(p_W, 1.0))[:3]
        return Scene(t_ns=int(round(t * 1e9)), arc_on=bool(arc), p_C_arc=p_C, hotness=self.plant.hotness,
                     job_line=int(line), layer=-1 if layer is None else int(layer))

    def _gate(self, target: float) -> None:
        """The emulator's clock asks to advance to `target`: wait until every frame before it is taken."""
        with self._clock:
            self._target = target
            self._clock.notify_all()
            deadline = time.monotonic() + 2.0  # a stuck camera must not freeze the controller
            while self._next_frame_t <= target and not self._stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    self.camera_stalls += 1
                    break
                self._clock.wait(left)

    def _camera_loop(self) -> None:
        period = 1.0 / self.s.fps
        while not self._stop.is_set():
            with self._clock:
                while self._target < self._next_frame_t and not self._stop.is_set():
                    self._clock.wait(0.1)
                frame_t = self._next_frame_t
            try:
                scene = self._scene()
                if scene is not None:
                    frame = self.renderer.render(scene)
                    if frame.delivered:
                        self._pub.put(frame.message())
                        self.frames_sent += 1
                    else:
                        self.frames_dropped += 1
            except Exception:  # the camera keeps going; the daemon counts what is missing
                log.exception("twin camera: frame failed")
            with self._clock:
                self._next_frame_t = max(frame_t + period, self._next_frame_t)
                self._clock.notify_all()

    # ---- lifecycle ------------------------------------------------------------------------------
    def state_bytes(self) -> bytes:
        with self._lock, tempfile.TemporaryDirectory() as d:
            p = Path(d) / "plant.npz"
            self.plant.save(p)
            return p.read_bytes()

    def status(self) -> dict:
        with self._lock:
            return {"layers": self.plant.layers, "hotness": self.plant.hotness,
                    "standoff_flags": {str(k): v for k, v in self.flags.items()},
                    "standoff_limit_mm": self.plant.params.standoff_limit_mm,
                    "frames_sent": self.frames_sent, "frames_dropped": self.frames_dropped,
                    "camera_stalls": self.camera_stalls,
                    "sim_time_s": self.emu.sim_time}

    def start(self) -> dict[str, int]:
        import zenoh

        ports = self.emu.start()
        self._pub = self.session.declare_publisher(self.keys.camera_frame,
                                                   congestion_control=zenoh.CongestionControl.BLOCK)

        def answer(query: Any, fn) -> None:
            try:
                query.reply(query.key_expr, fn())
            except Exception as e:  # pragma: no cover - reported to the querier
                query.reply_err(str(e))

        self._decls.append(self.session.declare_queryable(
            self.keys.twin_state, lambda q: answer(q, self.state_bytes)))
        self._decls.append(self.session.declare_queryable(
            self.keys.twin_status, lambda q: answer(q, lambda: json.dumps(self.status()))))
        self._decls.append(self.session.liveliness().declare_token(self.keys.twin_alive))
        self._thread = threading.Thread(target=self._camera_loop, name="twin-camera", daemon=True)
        self._thread.start()
        self.emu.gate = self._gate
        return ports

    def stop(self) -> None:
        self._stop.set()
        with self._clock:
            self._clock.notify_all()
        if self._thread:
            self._thread.join(5)
        for d in self._decls:
            d.undeclare()
        self._decls.clear()
        if self._pub is not None:
            self._pub.undeclare()
            self._pub = None
        self.emu.stop()
