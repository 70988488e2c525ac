"""The twin cell: the DX200 emulator, the deposition plant and the IR camera in one process.

What a real cell does, the twin does through the same boundaries:

- the controller is :class:`~arcloop.twin.dx200.emulator.Dx200Emulator` (FTP, port-80 commands,
  the UDP state stream to the daemon);
- when a layer job switches the arc on, the plant deposits the layer at the speeds the emulator
  executes its welding moves at (the job's own ``V=`` unless the station sets a move's time; a split
  layer followed through its parts, :func:`layer_welding_moves`) and the feed of its ``ARCON ASF#(n)`` (read back from the uploaded job, never from the
  supervisor), in its driving direction, on the part as it is (its surface, its heat); the base
  layer too, from its own job. When the arc goes off before the job's ARCOF (a hold, an alarm, an
  emergency stop, servo off), the part goes back to what it was before the layer and gets only the
  stretch the arc burnt on, in travel order (welding moves finished plus the fraction of the one
  under way); a job without ARCON (a dry run) deposits nothing;
- the camera robot (MA1440) is where its own jobs (``///GROUP1 RB2``) moved it in the emulator;
- while the arc burns, the camera renders frames of the arc where the kinematics put it: on the
  torch axis, at the height the plant's TRUE surface has under the torch, seen from the camera robot's
  pose through the twin's true camera chain (:mod:`arcloop.twin.camera_truth`: intrinsics, distortion,
  hand-eye, clock offset drawn per build around the cell config's, which the daemon keeps; with the
  IR scene effects); frames go out on ``arcloop/<cell>/camera/frame`` stamped with the emulator's
  controller clock (the clock of the state stream) plus the chain's offset and jitter. The camera
  renders while any job runs, with or without the arc;
- faults (:mod:`arcloop.twin.faults`) armed for a layer fire when its weld job starts its middle
  welding move (ftp-refuse: at the job's upload);
- when the cell config's ``camera.source.kind`` is ``genicam``, the camera is also a GigE Vision camera
  (:mod:`arcloop.twin.gv_feed`: an Aravis fake GigE Vision camera on 127.0.0.1:3956): every frame
  published goes to it too, the same bytes, and it streams it once to the GigE Vision client (the
  daemon's GenICam source), stamped with the same controller clock; the Zenoh publication stays for
  viewers. ``start()`` adds ``gv_camera`` (``address``, ``device_id``, ``gvcp_port``) to the ports the
  ready line prints; ``twin/status`` has ``gv_camera`` (what was sent, what was not, what it streams).

The part persists: ``arcloop/<cell>/twin/state`` answers with the plant's state (npz bytes), which the
supervisor keeps in the build store; a resumed build restarts the twin from it. ``twin/status``
answers JSON (layers deposited, hotness, stand-off flags, partial layers, faults fired).
"""
from __future__ import annotations

import functools
import json
import logging
import math
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from arcloop.bus.frames import encode_frame
from arcloop.bus.keys import Keys
from arcloop.config.cell import CellConfig
from arcloop.dx200.constants import feed_ipm_of_condition
from arcloop.inform import Job
from arcloop.util.paths import repo_path
from arcloop.twin.dx200.emulator import ArcEvent, Dx200Emulator, SegmentEvent
from arcloop.twin.calibrate import INTERLAYER_S
from arcloop.twin.camera_truth import CameraTruth, draw_camera_truth
from arcloop.twin.faults import ALARM_TEXT, Fault, FaultPlan, FaultRecord
from arcloop.twin.gv_feed import GvCameraFeed
from arcloop.twin.plant import Plant, PlantParams, PlantSnapshot
from arcloop.twin.renderer import Renderer, RendererConfig, Scene

log = logging.getLogger("arcloop.twin.cell")

_LAYER_IN_NAME = re.compile(r"_L(\d+)(?:_\d\d)?$")


@functools.lru_cache(maxsize=256)   # asked for every camera frame, of a few job names per layer
def layer_of_job(name: str) -> int | None:
    """The layer number in a job name ``<PART>_L<nnn>`` (parts ``_L<nnn>_01``), else None."""
    m = _LAYER_IN_NAME.search(name.upper())
    return int(m.group(1)) if m else None


def welding_lines(job: Job, n_segments: int) -> list[int] | None:
    """Job lines of a layer job's ``n_segments`` welding moves, in travel order: the MOVL / SMOVL between
    ARCON and ARCOF; in a job without ARCON (a dry run) the linear moves less the approach down and the
    retract up (the layout of arcloop.loop.layers). None when the job's moves do not fit the part."""
    ops = [i.op for i in job.instructions]
    linear = [i for i in job.instructions if i.motion is not None and i.op in ("MOVL", "SMOVL")]
    if "ARCON" in ops:
        out, arc = [], False
        for inst in job.instructions:
            if inst.op == "ARCON":
                arc = True
            elif inst.op == "ARCOF":
                break
            elif arc and inst.motion is not None and inst.op in ("MOVL", "SMOVL"):
                out.append(inst.index)
    elif len(linear) == n_segments + 2:
        out = [i.index for i in linear[1:-1]]
    else:
        out = [i.index for i in linear]
    return out if len(out) == n_segments else None


_PART_OF_SPLIT = re.compile(r"^(.*)_(\d\d)$")


def layer_welding_moves(load: Callable[[str], Job], name: str, n_segments: int) -> list[tuple[str, Any]] | None:
    """The welding moves of the layer whose ARCON ran in job ``name``, in travel order, as (job name upper
    case, instruction): the MOVL / SMOVL from its ARCON to the ARCOF. A split layer (parts ``<NAME>_01``,
    ``_02``, ... that the parent ``<NAME>`` CALLs in order, the arc on across the calls; arcloop.inform.writer)
    is followed from the part with the ARCON through the parent's later CALLs to the part with the ARCOF.
    ``load``: a job of the controller by name. None when the moves do not fit the part's ``n_segments``."""
    first = load(name)
    parts = [first]
    m = _PART_OF_SPLIT.match(name.upper())
    if m and "ARCOF" not in (i.op for i in first.instructions):
        try:
            parent = load(m.group(1))
        except Exception:   # no parent on the controller: only this part's moves
            parent = None
        calls = [(i.called_job or "").upper() for i in parent.instructions if i.op == "CALL"] if parent else []
        if name.upper() in calls:
            for child in calls[calls.index(name.upper()) + 1:]:
                job = load(child)
                parts.append(job)
                if "ARCOF" in (i.op for i in job.instructions):
                    break
    out: list[tuple[str, Any]] = []
    arc = False
    for job in parts:
        for inst in job.instructions:
            if inst.op == "ARCON":
                arc = True
            elif inst.op == "ARCOF":
                arc = False
                break
            elif arc and inst.motion is not None and inst.op in ("MOVL", "SMOVL"):
                out.append((job.name.upper(), inst))
    return out if len(out) == n_segments else None


def rigid_inverse(X_AB: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_BA, p_BA) of a rigid pose X_AB (4x4): the inverse without a general 4x4 inversion."""
    R_BA = X_AB[:3, :3].T
    return R_BA, -R_BA @ X_AB[:3, 3]


def table_height_mm(plan: Any) -> float:
    """The table's flattened height: the base layer's planned top less its thickness (0 in the
    planner's frame, where the base top is at ``base_thickness_mm``); 0 for a part without a base."""
    if plan.n_layers and bool(plan.is_base[0]):
        return float(np.mean(plan.h_d[0])) - float(plan.base_thickness_mm)
    return 0.0


def gv_camera_address(uri: str) -> str:
    """The loopback address the twin's GigE Vision camera answers on: the cell YAML's
    ``camera.source.uri`` when it is a 127.x.x.x address, else 127.0.0.1 (a device id is not an
    address: the daemon must open the twin's camera by IP, which the ready line gives)."""
    import ipaddress

    try:
        if ipaddress.IPv4Address(uri).is_loopback:
            return uri
    except ValueError:
        pass
    log.warning("camera.source.uri %r is not a loopback IPv4 address: the twin's GigE Vision camera serves "
                "127.0.0.1 (open it by that address)", uri)
    return "127.0.0.1"


def gv_link_mbps(width: int, height: int, fps: float, time_scale: float) -> float:
    """The link the twin camera's packets are paced to (Mbit/s): a GigE link (1000) unless the twin's
    wall frame rate (``fps`` x ``time_scale``) of Mono16 frames needs more than half of it; then twice
    what it needs (a time-scaled twin is faster than any real camera; pacing only spares the
    receiver's socket buffer a whole frame in one burst)."""
    need = fps * max(1.0, time_scale) * width * height * 2 * 8 * 1.05 / 1e6   # payload + GVSP/IP/UDP headers
    return max(1000.0, 2.0 * need)


@dataclass
class _LayerRun:
    """The layer job whose arc is (or was last) on: what it deposits and how far the arc got."""
    layer: int
    job: str                          # upper case
    direction: int
    v_path: np.ndarray                # per segment, path order: the job's V=, then the speed executed
    feed_ipm: float | None            # from its ARCON ASF#(n)
    planned: np.ndarray               # the surface the plan expects before the layer (per segment)
    lines: dict[tuple[str, int], int]  # (job, line) of a welding move -> its index in travel order
    seg_len: np.ndarray               # the plant's segment lengths in travel order
    segment_of: np.ndarray            # travel index -> path segment
    before: PlantSnapshot             # the part before the layer
    #: the stretches the arc burnt on: (from, to (None: the layer's end), arc-off time before it)
    stretches: list[tuple[float, float | None, float]] = field(default_factory=list)
    arc_from: float | None = 0.0      # where the arc burning now started (None: it is off)
    arc_gap: float = 0.0              # the arc-off time before that stretch (s)
    done: int = 0                     # welding moves finished
    off_t: float = 0.0                # controller time the arc last went off

    @property
    def length_mm(self) -> float:
        return float(self.seg_len.sum())

    @property
    def jobs(self) -> set[str]:
        """The job names (upper case) the layer's welding moves are in (more than one: a split layer)."""
        return {job for job, _ in self.lines}

    def stretches_now(self) -> list[tuple[float, float | None, float]]:
        """The stretches welded so far, the one the arc burns on now included (to the layer's end)."""
        return self.stretches + ([(self.arc_from, None, self.arc_gap)] if self.arc_from is not None else [])

    def at(self, job: str, line: int, fraction: float) -> float:
        """Path length (travel order) the torch has covered at ``line`` of ``job``, ``fraction`` into its step."""
        cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        k = self.lines.get((job.upper(), line))
        if k is None or k < self.done:
            return float(cum[min(self.done, len(self.seg_len))])
        return float(cum[k] + min(max(fraction, 0.0), 1.0) * self.seg_len[k])


@dataclass
class TwinSettings:
    time_scale: float = 20.0        # controller seconds per wall second
    dwell_speedup: float = 100.0    # a dwell (TIMER, arc off) runs this many times faster than time_scale
    fps: float = 30.0               # camera frames per controller second
    arc_offset_mm: float = 1.5      # the arc's bright centre above the surface (removed by calibration)
    seed: int = 0
    render_idle: bool = False       # render frames while no job runs (a real camera always streams)
    renderer: str = "auto"          # what draws the frames: auto | core (C++) | python (the NumPy reference)
    #: the twin's true camera chain (arcloop.twin.camera_truth); None: drawn here from the seed
    camera_truth: CameraTruth | None = None


class TwinCell:
    """The twin cell. ``faults``: armed for this process (:mod:`arcloop.twin.faults`); ``fault_record``:
    the JSON list they are recorded in (faults already in it are not armed again)."""

    def __init__(self, cfg: CellConfig, plan: Any, params: PlantParams, session: Any,
                 state_to: tuple[str, int] | None, settings: TwinSettings, state_file: Path | None = None,
                 faults: list[Fault] | None = None, fault_record: Path | None = None) -> None:
        from arcloop import core

        self.cfg = cfg
        self.plan = plan
        self.s = settings
        self.keys = Keys(cfg.cell)
        self.session = session
        self.model = core.CellModel.from_urdf_file(str(repo_path(cfg.urdf)))
        cam = cfg.camera
        # The camera as it really is (the frames are drawn through it); the daemon keeps the cell YAML's.
        self.truth = settings.camera_truth or draw_camera_truth(cam, settings.seed)
        tc = self.truth.true
        self.camera = core.CameraModel(fx=tc.fx, fy=tc.fy, cx=tc.cx, cy=tc.cy, distortion=list(tc.distortion),
                                       width=cam.width, height=cam.height, X_FC=tc.X_FC_array)
        self.X_FC = tc.X_FC_array
        self._X_FC_configured = np.array(cam.hand_eye_matrix())   # what the plan aimed the camera robot with
        self._chain_rng = np.random.default_rng([int(settings.seed), 0x57A])   # stamp jitter, arc wander
        self._wander_mm = 0.0         # the arc's wander now (a random process in controller time)
        self._X_FC_of_layer: dict[int, np.ndarray] = {}
        self._stamp_offset_s = 0.0    # the last frame's stamp minus its controller instant
        self._core = core
        n = plan.n_segments
        pts = np.asarray(plan.path_xy, float)
        seg_len = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
        self.table_mm = table_height_mm(plan)
        if state_file is not None and Path(state_file).is_file():
            self.plant = Plant.load(state_file, params)
            log.info("twin part restored from %s: %d layers deposited", state_file, self.plant.layers)
        else:
            self.plant = Plant(params, n, seg_len, seed=settings.seed)
            # the part starts as the bare table: the base layer's job deposits the base on it
            self.plant.set_surface(np.full(n, self.table_mm))
        # The part frame on the table (the plan's placement), from the first layer's pose.
        X_WS0 = core.forward_kinematics(self.model, "d500b", np.asarray(plan.q_pos[0, 0], float))
        self.X_SP = np.linalg.inv(X_WS0) @ np.asarray(plan.X_WP[0], float)
        self.camera_q = self._camera_joints()
        ctl = cfg.controller
        if not ctl.ftp_password:
            # An empty password is an open door (anyone on the host may replace the running job): said, not
            # refused, as the stock config's tests log in so; arcloop build's twin gets a login per build.
            log.warning("controller.ftp_password is empty: the twin's FTP server (%s) lets anyone who reaches it "
                        "replace jobs", ctl.host)
        # The controller's servers (FTP, port 80, HSES) on the cell YAML's address only, with its login.
        if not (math.isfinite(settings.dwell_speedup) and 1.0 <= settings.dwell_speedup <= 1000.0):
            raise ValueError(f"dwell speed-up: expected 1..1000, got {settings.dwell_speedup}")
        # An interpass wait is a TIMER with the arc off: the controller only counts. The twin lets that
        # pass faster (the part cools by its controller time all the same; the camera streams at the rate
        # the daemon set for no armed layer); the speed-up counts arc-on and motion time only.
        self.emu = Dx200Emulator(host=ctl.host, state_to=state_to, time_scale=settings.time_scale,
                                 ftp_user=ctl.ftp_user, ftp_password=ctl.ftp_password,
                                 dwell_time_scale=settings.time_scale * settings.dwell_speedup)
        # Where the camera robot was left: the twin starts it at the plan's first camera pose; from there
        # only the layers' camera jobs (RB2) move it.
        self.emu.set_robot2(self.camera_q[0])
        # Controller time stands still between jobs: the part cools by the arc-off time of the jobs
        # themselves, at least INTERLAYER_S (the torch return the plant was calibrated with).
        self.emu.idle_clock = False
        self.emu.on_arc(self._on_arc)
        self.emu.on_segment(self._on_segment)
        self.faults = FaultPlan(list(faults or []), FaultRecord(fault_record))
        self.emu.refuse_upload = self._refuse_upload
        self._camera_lost = False                # the camera-loss fault fired: no more frames
        self._trigger: dict[str, int | None] = {}    # job -> line of its middle welding move
        fx = self.truth.scene
        ideal = self.truth.camera_errors == "none"
        self.renderer = Renderer(RendererConfig(width=cam.width, height=cam.height, fps=settings.fps,
                                                spatter_per_frame=fx.spatter_per_frame, peak_jitter=fx.flicker,
                                                reflection_fraction=fx.reflection,
                                                saturation_probability=fx.saturation_probability,
                                                dropout_probability=fx.frame_drop,
                                                arc_invisible_probability=0.0 if ideal else 0.01),
                                 projector=self._project, seed=settings.seed, backend=settings.renderer)
        self._seams: tuple[int, int] | None = None   # the welded layer's first and last segment (travel order)
        self._render_surface: np.ndarray | None = None   # the plant's true surface samples the camera sees
        self._p_P = np.asarray(plan.p_P, float)          # path points per layer in the part frame (closed: n+1)
        #: the frame's geometry in one core call (None: a core without it, or a plan without the flattening:
        #: the NumPy reference, _arc_point_reference)
        self._arc_scene = None
        if settings.renderer != "python" and hasattr(core, "TwinArcScene") and hasattr(plan, "axis_point_P"):
            self._arc_scene = core.TwinArcScene(self.model, self.X_SP, np.asarray(plan.axis_point_P, float),
                                                np.asarray(plan.axis_dir_P, float), float(plan.layer_angle_rad),
                                                float(plan.base_thickness_mm))
        self._lock = threading.Lock()
        self._layer: int | None = None           # layer being welded
        self._run: _LayerRun | None = None       # the layer job whose arc is or was last on
        self._line_to_segment: dict[tuple[str, int], int] = {}   # (job, line) -> path segment
        self._render_heights: np.ndarray | None = None
        self._last_arc_off: float | None = None
        self.flags: dict[int, float] = {}        # layer -> max CTWD (mm) when past the stand-off limit
        #: layer -> the stretch welded when its arc went off before ARCOF
        self.partial: dict[int, dict[str, Any]] = {}
        self.frames_sent = 0
        self.frames_dropped = 0
        self._stop = threading.Event()
        self._next_frame_t = 0.0      # controller time of the next frame (the camera's instants on the clock)
        self._period = 1.0 / settings.fps
        #: the frame rate the daemon asked last (camera/control; None: none asked): the clock's thread takes
        #: it up at its next instant (the subscriber only writes this one attribute: no lock with the clock)
        self._fps_asked: float | None = None
        self.fps_now = settings.fps               # the camera's rate now (at most settings.fps: its fastest)
        self.camera_rate_changes = 0
        self.camera_control_bad = 0
        self._frame_lock = threading.Lock()   # held while a frame is taken or published (stop() waits for it)
        self._pending: list[tuple[bytes, bytes | None]] = []   # frames taken in this clock step, not yet published
        #: the camera no longer holds the clock through a gate (it takes its frames on the clock's thread):
        #: kept in twin/status, always 0
        self.camera_stalls = 0
        self._decls: list[Any] = []
        self._pub = None
        #: the GigE Vision camera the frames also go to (camera.source.kind genicam), else None
        self.gv_camera: GvCameraFeed | None = None
        if cam.source.kind == "genicam":
            link = gv_link_mbps(cam.width, cam.height, settings.fps, settings.time_scale)
            self.gv_camera = GvCameraFeed(cam.width, cam.height, fps=settings.fps,
                                          address=gv_camera_address(cam.source.uri), link_mbps=link)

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
            X_WF = X_WC @ np.linalg.inv(self._X_FC_configured)
            qc, info = core.inverse_kinematics(self.model, "ma1440", X_WF, seed, frame="flange")
            if info["status"] != "solved":
                raise RuntimeError(f"twin: no camera-robot pose for layer {i}: {info['status']}")
            out[i] = np.asarray(qc).ravel()
            seed = out[i]
        return out

    def _project(self, p_C: np.ndarray) -> np.ndarray:
        """Pixels (N x 2) of camera-frame points by the twin's true camera, in one core call; NaN behind it."""
        return self.camera.project_points(np.atleast_2d(p_C))

    def _flame_point_W(self, X_WT: np.ndarray, X_WP: np.ndarray, height: float) -> np.ndarray:
        """The point on the torch axis whose flattened height is `height`."""
        s, _ = self._flame_axis(X_WT, X_WP, height)
        return X_WT[:3, 3] + s * X_WT[:3, 2]

    def _flame_axis(self, X_WT: np.ndarray, X_WP: np.ndarray, height: float) -> tuple[float, float]:
        """(s, d): the distance along the torch axis (tool z, from the TCP) of the point whose flattened height
        is `height`, and the height's derivative along the axis there (Newton on the axis, the derivative
        by central differences). The residual and both difference points go to the core's flattening in
        one call: a third of the calls of evaluating them one by one (the camera's hot path)."""
        p_T, z_T = X_WT[:3, 3], X_WT[:3, 2]
        R_PW, p_PW = rigid_inverse(X_WP)
        offsets = np.array([0.0, 1e-3, -1e-3])
        s, d = 0.0, -1.0
        for _ in range(8):
            pts_W = p_T[None, :] + (s + offsets)[:, None] * z_T[None, :]
            f = self.plan.flatten_height(pts_W @ R_PW.T + p_PW) - height   # the planner's convention
            r = float(f[0])
            if abs(r) < 1e-6:
                break
            d = float(f[1] - f[2]) / 2e-3
            if abs(d) < 1e-9:
                break
            s -= r / d
        return s, d

    # ---- the plant, driven by the arc ------------------------------------------------------------
    def _on_arc(self, ev: ArcEvent) -> None:
        if ev.on and ev.reason == "resume":
            self._arc_resume(ev)
        elif ev.on:
            self._arc_on(ev)
        else:
            self._arc_off(ev)

    def _feed_of(self, condition: int | None, job: str) -> float | None:
        """The wire feed (ipm) of an ARCON's ASF# number (None: the plant's reference feed)."""
        if condition is None:
            return None
        try:
            return feed_ipm_of_condition(condition)
        except ValueError as e:
            log.warning("job %s: %s; deposited at the reference feed", job, e)
            return None

    def _arc_on(self, ev: ArcEvent) -> None:
        layer = layer_of_job(ev.job)
        plan = self.plan
        if layer is None or not (0 <= layer < plan.n_layers):
            log.warning("arc on in job %s: not a layer job of this plan; nothing deposited", ev.job)
            return
        n = plan.n_segments
        # the job as uploaded and validated by the controller (its parts, when the layer is split)
        moves = layer_welding_moves(self.emu.job, ev.job, n)
        if moves is None:
            log.warning("job %s: its welding moves do not match the plan's %d segments: nothing deposited", ev.job, n)
            return
        lines = [(job, inst.index) for job, inst in moves]
        speeds = [float(inst.motion.speed) for _, inst in moves]
        pi, si = plan.traversal(layer)
        v_path = np.empty(n)
        v_path[si] = speeds
        direction = int(plan.directions[layer])
        planned = np.asarray(plan.h_d[layer - 1], float) if layer > 0 else np.full(n, self.table_mm)
        with self._lock:
            if self._last_arc_off is not None:
                self.plant.cool(max(INTERLAYER_S, ev.time_s - self._last_arc_off))
            run = _LayerRun(layer, ev.job.upper(), direction, v_path, self._feed_of(ev.condition, ev.job), planned,
                            {key: k for k, key in enumerate(lines)}, self.plant.segment_length_mm[si].copy(),
                            np.asarray(si, int).copy(), self.plant.snapshot())
            self._run = run
            self.partial.pop(layer, None)
            # the whole layer at once at the job's speeds (what the camera renders); each welding move's
            # executed speed replaces its V= as the move starts, and the layer is cut back if the arc stops
            self._deposit(run, [(0.0, None, 0.0)])
            self._line_to_segment = {key: int(si[k]) for k, key in enumerate(lines)}
            self._layer = layer
        log.debug("layer %d: deposited at %.1f..%.1f mm/s", layer, min(speeds), max(speeds))

    def _deposit(self, run: _LayerRun, stretches: list[tuple[float, float | None, float]]) -> None:
        """The part as before ``run``'s layer plus ``stretches`` of it (one layer in the history)."""
        p = self.plant
        p.restore(run.before)
        ctwd, flagged = [], False
        for i, (a, b, gap) in enumerate(stretches):
            if i:
                p.cool(gap)
            res = p.deposit_layer(run.v_path, run.direction, planned_surface_mm=run.planned, feed_ipm=run.feed_ipm,
                                  welded_from_mm=a, welded_length_mm=b)
            welded = res.dh_mm > 0
            ctwd.append(res.ctwd_mm[welded] if welded.any() else res.ctwd_mm)
            flagged |= res.flagged
        p.history = [h.copy() for h in run.before.history] + [p.segment_heights()]
        p.flags = list(run.before.flags) + [flagged]
        self.flags.pop(run.layer, None)
        if flagged:
            self.flags[run.layer] = float(np.max(np.concatenate(ctwd)))
        # The camera sees the part as it is: the plant's true surface (the measurement's errors come from
        # the camera chain, arcloop.twin.camera_truth; Plant.measure is the in-process stand-in).
        self._render_heights = p.segment_heights()
        self._render_surface = p.surface_mm.copy()
        self._seams = (int(run.segment_of[0]), int(run.segment_of[-1]))

    def _arc_off(self, ev: ArcEvent) -> None:
        with self._lock:
            self._last_arc_off = ev.time_s
            run = self._run
            if run is None or run.arc_from is None:
                return
            if ev.reason == "ARCOF":
                run.arc_from = None
                self._run = None      # welded to its end: the layer stands as deposited
                return
            to = run.at(ev.job, ev.line, ev.fraction)
            if to >= run.length_mm - 1e-9:
                run.arc_from = None
                self._run = None      # the job ended with the arc on at the layer's end: nothing to cut
                return
            run.stretches.append((run.arc_from, to, run.arc_gap))
            run.arc_from, run.off_t = None, ev.time_s
            self._deposit(run, run.stretches)
            welded = sum(b - a for a, b, _ in run.stretches)
            self.partial[run.layer] = {"welded_mm": welded, "length_mm": run.length_mm,
                                       "reason": ev.reason, "job": ev.job, "line": ev.line}
        log.warning("layer %d: the arc went off (%s) at line %d of %s after %.1f of %.1f mm: only that is deposited",
                    run.layer, ev.reason, ev.line, ev.job, welded, run.length_mm)

    def _arc_resume(self, ev: ArcEvent) -> None:
        """START after a hold struck the arc again mid-layer: the rest of the layer is welded from here."""
        with self._lock:
            run = self._run
            if run is None or run.arc_from is not None or ev.job.upper() not in run.jobs:
                log.warning("arc re-struck in job %s line %d: not the layer being welded; nothing deposited",
                            ev.job, ev.line)
                return
            run.arc_from = run.at(ev.job, ev.line, ev.fraction)
            run.arc_gap = ev.time_s - run.off_t
            self.partial.pop(run.layer, None)
            self._deposit(run, run.stretches_now())

    def _executed_speed(self, ev: SegmentEvent) -> None:
        """A welding move of the layer starts: the speed the controller executes it at (its TCP path length
        over its duration; below V= when the station's joint speed, not V=, sets the time) is what it
        deposits at. A change re-deposits the layer (same noise: the plant restarts from its snapshot)."""
        with self._lock:
            run = self._run
            k = run.lines.get((ev.job.upper(), ev.line)) if run is not None else None
            if k is None or not (ev.duration_s > 0 and ev.length_mm > 0):
                return
            v = ev.length_mm / ev.duration_s
            seg = int(run.segment_of[k])
            if abs(v - run.v_path[seg]) <= 1e-9 * run.v_path[seg]:
                return
            log.debug("layer %d: line %d of %s executed at %.3f mm/s (V=%.3f)", run.layer, ev.line, ev.job, v,
                      run.v_path[seg])
            run.v_path[seg] = v
            if run.arc_from is not None:
                self._deposit(run, run.stretches_now())

    # ---- faults -----------------------------------------------------------------------------------
    def _on_segment(self, ev: SegmentEvent) -> None:
        if ev.kind == "end":
            with self._lock:
                run = self._run
                k = run.lines.get((ev.job.upper(), ev.line)) if run is not None else None
                if k is not None:
                    run.done = max(run.done, k + 1)
            return
        self._executed_speed(ev)
        faults = self.faults.armed_for(layer_of_job(ev.job), upload=False)
        if not faults:
            return
        key = ev.job.upper()
        if ev.step <= 1 or key not in self._trigger:   # a job (re)starts: read its lines again
            lines = welding_lines(self.emu.job(ev.job), self.plan.n_segments)
            self._trigger[key] = lines[len(lines) // 2] if lines else None
            if lines is None:
                log.warning("job %s: no welding moves matching the plan; its faults cannot fire", ev.job)
        if ev.line != self._trigger.get(key):
            return
        for f in faults:
            if self.faults.take(f, ev.time_s, ev.job, ev.line):
                log.warning("twin fault %s fires at line %d of %s (t = %.2f s)", f, ev.line, ev.job, ev.time_s)
                self._fire(f.kind)

    def _fire(self, kind: str) -> None:
        """Plays a mid-layer fault (on the emulator's clock thread, with no lock of the twin held)."""
        if kind == "alarm":
            self.emu.raise_alarm(ALARM_TEXT)
        elif kind == "pendant-hold":
            self.emu.pendant_hold()
        elif kind == "estop":
            self.emu.emergency_stop()
        elif kind == "state-loss":
            self.emu.stop_state_stream()
        elif kind == "camera-loss":
            self._camera_lost = True
            self.emu.instants = None      # the clock no longer stops for a camera that is gone

    def _refuse_upload(self, file_name: str) -> str | None:
        name = file_name[:-4] if file_name.upper().endswith(".JBI") else file_name
        for f in self.faults.armed_for(layer_of_job(name), upload=True):
            if self.faults.take(f, self.emu.sim_time, name, 0):
                log.warning("twin fault %s: the upload of %s is refused", f, file_name)
                return f"refused by the controller (twin fault {f})"
        return None

    # ---- the camera -------------------------------------------------------------------------------
    def _scene(self, idle_frame: bool = False) -> Scene | None:
        """The scene of now; None while no job runs (unless ``render_idle``, or ``idle_frame``: the frame
        after a job)."""
        snap = self.emu.snapshot()
        t, running, arc, line = snap.time_s, snap.running, snap.arc_on, snap.line
        rq, sq, cq = snap.robot_q, snap.station_q, snap.robot2_q
        if not running and not (self.s.render_idle or idle_frame):
            return None
        with self._lock:
            layer = layer_of_job(snap.job) if snap.job else None   # a dry run's layer too
            layer = self._layer if layer is None else layer
            heights = self._render_heights
            seg = self._line_to_segment.get((snap.job.upper(), line))
            seams = self._seams
            surface = self._render_surface
            # The part cools while the arc is off (between layers, during an interpass wait): the camera
            # sees that; the plant's state itself cools at the next ARCON.
            off_s = t - self._last_arc_off if (self._last_arc_off is not None and not arc) else 0.0
            hotness = self.plant.hotness_after(off_s)
        X_FC = self._camera_on_flange(layer)
        above = 0.0
        on_surface = bool(arc and heights is not None and seg is not None)
        if on_surface:
            fx = self.truth.scene
            # the arc's bright centre above the true surface, wandering; higher on the seams (arc start, crater fill)
            above = self.s.arc_offset_mm + self._arc_wander()
            if seams is not None:
                above += fx.seam_start_rise_mm if seg == seams[0] else fx.seam_stop_rise_mm if seg == seams[1] else 0.0
        else:
            arc = arc and seg is not None
        geometry = self._arc_point if self._arc_scene is not None else self._arc_point_reference
        p_C, p_C_mirror = geometry(rq, sq, cq, X_FC, on_surface, above, layer, seg, surface, heights)
        # The camera's stamp: the controller instant plus the camera-to-controller offset and the stamp's jitter.
        offset = self.truth.true.time_offset_s
        if self.truth.scene.stamp_jitter_s > 0:
            offset += self.truth.scene.stamp_jitter_s * float(self._chain_rng.standard_normal())
        self._stamp_offset_s = offset
        return Scene(t_ns=int(round((t + offset) * 1e9)), arc_on=bool(arc), p_C_arc=p_C, hotness=hotness,
                     job_line=int(line), layer=-1 if layer is None else int(layer), p_C_mirror=p_C_mirror)

    def _chord(self, layer: int | None, surface: np.ndarray | None) -> np.ndarray | None:
        """The layer's path points in P that the true surface is sampled along (n + 1), None if unknown."""
        n = self.plan.n_segments
        if surface is None or layer is None or not (0 <= layer < len(self._p_P)) or self._p_P.shape[1] < n + 1:
            return None
        return self._p_P[layer, :n + 1]

    def _arc_point(self, rq: np.ndarray, sq: np.ndarray, cq: np.ndarray, X_FC: np.ndarray, on_surface: bool,
                   above: float, layer: int | None, seg: int | None, surface: np.ndarray | None,
                   heights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(p_C, p_C_mirror or None) of the frame, by the core (core.TwinArcScene): the arc's bright centre
        ``above`` the true surface under the torch when ``on_surface`` (the segment's planned height when the
        surface is unknown), else the TCP. :meth:`_arc_point_reference` is the same in NumPy."""
        chord = self._chord(layer, surface) if on_surface else None
        fallback = float(heights[seg]) if on_surface else 0.0
        return self._arc_scene.compute(rq, sq, cq, X_FC, on_surface, above, -1 if seg is None else int(seg), surface,
                                       chord, bool(self.plant.closed), fallback, self.truth.scene.reflection > 0)

    def _arc_point_reference(self, rq: np.ndarray, sq: np.ndarray, cq: np.ndarray, X_FC: np.ndarray,
                             on_surface: bool, above: float, layer: int | None, seg: int | None,
                             surface: np.ndarray | None, heights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`_arc_point` in NumPy through the core's single calls (forward kinematics, flattening)."""
        core = self._core
        X_WT = core.forward_kinematics(self.model, "ma2010", rq)
        X_WP = core.forward_kinematics(self.model, "d500b", sq) @ self.X_SP
        X_WC = core.forward_kinematics(self.model, "ma1440", cq, frame="flange") @ X_FC
        R_CW, p_CW = rigid_inverse(X_WC)
        p_C_mirror = None
        if on_surface:
            h = self._surface_under_torch(X_WT, X_WP, layer, seg, surface)
            s, d = self._flame_axis(X_WT, X_WP, (float(heights[seg]) if h is None else h) + above)
            p_W = X_WT[:3, 3] + s * X_WT[:3, 2]
            if self.truth.scene.reflection > 0 and abs(d) > 1e-9:   # the arc mirrored about the surface
                p_C_mirror = R_CW @ (p_W - (2.0 * above / d) * X_WT[:3, 2]) + p_CW
        else:
            p_W = X_WT[:3, 3]
        return R_CW @ p_W + p_CW, p_C_mirror

    def _surface_under_torch(self, X_WT: np.ndarray, X_WP: np.ndarray, layer: int | None, seg: int,
                             surface: np.ndarray | None) -> float | None:
        """The plant's true surface where the torch is along segment ``seg`` (its samples interpolated at the
        torch's projection onto the segment's chord in the part frame), None when that cannot be said."""
        chord = self._chord(layer, surface)
        if chord is None:
            return None
        sps = surface.size // self.plan.n_segments
        R_PW, p_PW = rigid_inverse(X_WP)
        p = R_PW @ X_WT[:3, 3] + p_PW
        a, b = chord[seg], chord[seg + 1]
        ab = b - a
        den = float(ab @ ab)
        frac = min(max(float((p - a) @ ab) / den, 0.0), 1.0) if den > 0 else 0.5
        x = seg * sps + frac * sps - 0.5            # sample j of the segment sits at (j + 0.5) / sps
        if not self.plant.closed:
            x = min(max(x, 0.0), surface.size - 1.0)
        i0 = int(math.floor(x))
        w = x - i0
        return float((1.0 - w) * surface[i0 % surface.size] + w * surface[(i0 + 1) % surface.size])

    def _arc_wander(self) -> float:
        """The arc's bright centre along the torch axis, this frame (mm): a stationary Ornstein-Uhlenbeck
        process stepped by one frame period of controller time, plus the frame's flutter."""
        fx = self.truth.scene
        if fx.arc_wander_mm <= 0 and fx.arc_flutter_mm <= 0:
            return 0.0
        a = math.exp(-1.0 / (self.fps_now * max(fx.arc_wander_corr_s, 1e-6)))
        z = self._chain_rng.standard_normal(2)
        self._wander_mm = a * self._wander_mm + fx.arc_wander_mm * math.sqrt(1.0 - a * a) * float(z[0])
        return self._wander_mm + fx.arc_flutter_mm * float(z[1])

    def _camera_on_flange(self, layer: int | None) -> np.ndarray:
        """The true hand-eye with the camera robot's pose error at this layer (its repeatability, unseen by
        the encoders: drawn per layer from the build's seed, the same on a resumed build)."""
        fx = self.truth.scene
        if layer is None or (fx.camera_repeat_deg <= 0 and fx.camera_repeat_mm <= 0):
            return self.X_FC
        X = self._X_FC_of_layer.get(layer)
        if X is None:
            from arcloop.twin.camera_truth import rotation_from_axis_angle

            r = np.random.default_rng([int(self.truth.seed), 0x1A7, int(layer)]).standard_normal(6)
            dX = np.eye(4)
            dX[:3, :3] = rotation_from_axis_angle(np.radians(fx.camera_repeat_deg) * r[:3])
            dX[:3, 3] = fx.camera_repeat_mm * r[3:]
            X = self._X_FC_of_layer[layer] = self.X_FC @ dX
        return X

    # The camera's instants on the emulator's clock (arcloop.twin.dx200.state_stream.Instants): the clock
    # stops at every frame time while a job runs and the frame is taken there, on the clock's thread. The
    # controller stands still until the frame is published (the Zenoh publication blocks when the daemon
    # falls behind), so the twin runs as fast as its slowest part, never faster than --time-scale, and no
    # frame is skipped.
    def next_instant(self) -> float:
        asked = self._fps_asked
        if asked is not None and min(asked, self.s.fps) != self.fps_now:
            self._set_rate(min(asked, self.s.fps))
        return self._next_frame_t

    def _set_rate(self, fps: float) -> None:
        """The camera's frame rate from now (clock thread): a faster rate's first frame comes one new period
        from now, not at the slow rate's next instant."""
        self.fps_now = fps
        self._period = 1.0 / fps
        self._next_frame_t = min(self._next_frame_t, self.emu.sim_time + self._period)
        self.camera_rate_changes += 1

    def _on_camera_control(self, sample: Any) -> None:
        """camera/control from the daemon: {"fps": frames per second} (its rate for no armed layer, or its full
        rate when it arms one), as a GenICam camera takes AcquisitionFrameRate."""
        try:
            fps = float(json.loads(bytes(sample.payload.to_bytes()))["fps"])
            if not (math.isfinite(fps) and 0.0 < fps <= 1000.0):
                raise ValueError(f"fps {fps} not in (0, 1000]")
        except (ValueError, KeyError, TypeError) as e:
            self.camera_control_bad += 1
            log.warning("twin camera: camera/control not understood (%s): ignored", e)
            return
        self._fps_asked = fps

    def at_instant(self, t: float, after_job: bool = False) -> None:
        with self._frame_lock:
            if not self._stop.is_set():
                self._take_frame(after_job)
        self._next_frame_t = t + self._period

    def after_step(self) -> None:
        with self._frame_lock:
            self._flush()

    def after_job_horizon_s(self) -> float:
        return 1.0 / self.s.fps + 1e-3    # one period at the camera's fastest rate

    def _flush(self) -> None:
        """Publishes the frames taken and not yet published (under the frame lock)."""
        pending, self._pending = self._pending, []
        if self._pub is not None:
            for msg, gv_msg in pending:
                self._publish(msg, gv_msg)

    def _take_frame(self, after_job: bool = False) -> None:
        """Renders the frame of now (the emulator standing at the frame's instant) into its messages,
        published after the clock step's state packet (:meth:`after_step`). ``after_job``: the camera's
        frame after a job stopped (rendered with no job running)."""
        try:
            scene = None if self._camera_lost else self._scene(idle_frame=after_job)
            if scene is not None:
                frame = self.renderer.render(scene)
                if frame.delivered:
                    gv_msg = None
                    if self.gv_camera is not None:
                        # A camera's clock runs at the host's rate: the GigE Vision frame carries the
                        # host time it was rendered at, when the emulator stands at the frame's instant,
                        # which is what the daemon's HSES poll reads at that time.
                        # The chain's offset and jitter ride on it in host time (the controller runs
                        # time_scale x faster than the host clock).
                        host_ns = time.monotonic_ns() + int(self._stamp_offset_s * 1e9 / max(1.0, self.s.time_scale))
                        gv_msg = encode_frame(frame.pixels, host_ns, frame.index, frame.job_line,
                                              frame.layer, frame.flags)
                    self._pending.append((frame.message(), gv_msg))
                else:
                    self.frames_dropped += 1
        except Exception:  # the camera keeps going; the daemon counts what is missing
            log.exception("twin camera: frame failed")

    def _publish(self, msg: bytes, gv_msg: bytes | None) -> None:
        try:
            if gv_msg is not None and self.gv_camera is not None:
                # Waits for room (the emulator stands still meanwhile, as for the Zenoh publication's
                # BLOCK); counts what it could not send within 2 s.
                self.gv_camera.send(gv_msg, wait_s=2.0)
            self._pub.put(msg)
            self.frames_sent += 1
        except Exception:  # the camera keeps going; the daemon counts what is missing
            log.exception("twin camera: frame failed")

    # ---- lifecycle ------------------------------------------------------------------------------
    def state_bytes(self) -> bytes:
        """The plant's state (npz bytes, Plant.load reads them): the build stores it with each welded layer."""
        with self._lock:
            return self.plant.to_bytes()

    def status(self) -> dict:
        with self._lock:
            return {"layers": self.plant.layers, "hotness": self.plant.hotness,
                    "standoff_flags": {str(k): v for k, v in self.flags.items()},
                    "standoff_limit_mm": self.plant.params.standoff_limit_mm,
                    "frames_sent": self.frames_sent, "frames_dropped": self.frames_dropped,
                    "camera_fps": self.fps_now, "camera_rate_changes": self.camera_rate_changes,
                    "camera_control_bad": self.camera_control_bad,
                    "camera_stalls": self.camera_stalls, "renderer": self.renderer.backend,
                    "partial_layers": {str(k): v for k, v in self.partial.items()},
                    "faults_armed": [str(f) for f in self.faults.armed],
                    "faults_fired": [f.to_dict() for f in self.faults.fired],
                    "camera_lost": self._camera_lost,
                    "gv_camera": self.gv_camera.status() if self.gv_camera is not None else None,
                    "camera_truth": self.truth.to_dict(),
                    "sim_time_s": self.emu.sim_time, "motion_arc_time_s": self.emu.motion_arc_time,
                    "clock": self.emu.clock_stats()}

    def start(self) -> dict[str, Any]:
        import zenoh

        gv: dict[str, Any] | None = None
        if self.gv_camera is not None:
            try:
                info = self.gv_camera.start()
            except (OSError, RuntimeError) as e:   # its own stderr (the twin's) says why
                log.error("twin: the GigE Vision camera did not start: %s", e)
                raise
            gv = {"address": info["address"], "device_id": info["device_id"], "gvcp_port": info["gvcp_port"]}
        ports: dict[str, Any] = dict(self.emu.start())
        if gv is not None:
            ports["gv_camera"] = gv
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
        self._decls.append(self.session.declare_subscriber(self.keys.camera_control, self._on_camera_control))
        self._decls.append(self.session.liveliness().declare_token(self.keys.twin_alive))
        self.emu.instants = self
        return ports

    def stop(self) -> None:
        self._stop.set()
        self.emu.instants = None
        if self._frame_lock.acquire(timeout=5.0):   # a frame being taken ends before its publisher goes,
            try:                                     # and what was taken goes out
                self._flush()
            finally:
                self._frame_lock.release()
        for d in self._decls:
            d.undeclare()
        self._decls.clear()
        if self._pub is not None:
            self._pub.undeclare()
            self._pub = None
        if self.gv_camera is not None:
            final = self.gv_camera.stop(timeout_s=1.0)
            st = self.gv_camera.status()
            lost = sum(st.get("not_sent", {}).values()) if isinstance(st.get("not_sent"), dict) else 0
            # what the twin could not stream is a warning (the daemon sees it as missing frames)
            unsent = lost + int(final.get("frames_rejected", 0)) + int(final.get("send_errors", 0)) + \
                int(final.get("not_loopback", 0)) + int(final.get("frames_without_client", 0))
            (log.warning if unsent else log.info)(
                "twin GigE Vision camera stopped: %s; feed %s", final, st)
        self.emu.stop()
