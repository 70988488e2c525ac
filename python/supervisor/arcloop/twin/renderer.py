"""The twin's IR camera: 16-bit frames of the arc as a FLIR A320 sees it, published over Zenoh.

Frames are in the sensor's native orientation (320 wide x 240 high by default), raw counts.
What is drawn (parameters in :class:`RendererConfig`):

- background: the scene at ambient, raw counts with sensor noise;
- the arc's hot core where the projection puts the arc point (a point on the torch axis):
  a Gaussian core (slightly taller than wide: the arc column) plus a power-law halo, clipped
  at the sensor's 16-bit range;
- the bead and part glow: the freshly deposited bead behind the arc (a trail of points in
  the camera frame) cooling with distance, and a part glow that scales with the part's hotness;
- spatter: a few small hot droplets near the arc in some frames;
- the weld pool's reflection of the arc (``reflection_fraction``): a dimmer blob at the arc point
  mirrored about the surface (``Scene.p_C_mirror``), flickering with the arc and with the pool;
- flicker (``peak_jitter``): the arc's frame-to-frame intensity; saturated frames
  (``saturation_probability``): a flash whose core is clipped at the sensor's range, a wide plateau;
- dropouts (frames the camera did not deliver: the index advances, nothing is published) and
  arc-off frames (arc commanded on but not visible: short-circuits; or the arc is off).

Drawing: :meth:`Renderer.render` takes the frame's random draws in one call (``IR_SCENE_UNIFORMS``
uniforms, each with a fixed role: arcloop/camera/ir_scene.h), then a backend decides the frame from them
(whether the arc is visible, the frame delivered, where each blob goes and how bright) and draws the blobs
onto a held background: ``"core"``, the C++ ``arcloop.core.IrRasterizer.render_scene`` (the default when the
core is built), one call into the frame message; or ``"python"``, the NumPy reference (:meth:`Renderer.decide`,
:meth:`Renderer._blob`). Both decide with the same arithmetic, compute each blob in float64 and add it into
the float32 frame in the same order; tests/test_renderer.py holds them to within one count per pixel (an ulp
of ``exp`` at a truncation edge).

Geometry: the caller gives the arc point and the bead trail in the camera frame C (mm,
OpenCV convention: z along the optical axis, x right, y down); they come from the emulator's
joint states through the kinematics and the camera's hand-eye pose (``X_CW = X_WC^-1``).
:func:`pinhole_projector` is the stand-in projection (docs/process.md, camera intrinsics, no
distortion); ``camera_model_projector`` uses the project's C++ CameraModel when it is bound.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field as dc_field
from typing import Callable, Iterator

import numpy as np

from arcloop.bus.frames import FLAG_ARC_ON, FLAG_ARC_VISIBLE, encode_frame

log = logging.getLogger("arcloop.twin.renderer")

Projector = Callable[[np.ndarray], np.ndarray]   # (N, 3) points in C (mm) -> (N, 2) pixels (u, v)

A320_FX, A320_FY, A320_CX, A320_CY = 724.708, 722.781, 177.986, 137.794

#: uniforms per frame and their roles: arcloop/camera/ir_scene.h (kIrSceneUniforms), the same here
IR_SCENE_MAX_SPATTER = 16
IR_SCENE_UNIFORMS = 8 + 4 * IR_SCENE_MAX_SPATTER
_NO_BLOBS = np.zeros((0, 8))


def poisson_by_inversion(mean: float, u: float, cap: int) -> int:
    """Poisson(``mean``) of uniform ``u`` in [0, 1) by inversion, at most ``cap`` (the core's
    PoissonByInversion): the smallest k with u < P(N <= k)."""
    p = math.exp(-mean)
    cdf = p
    k = 0
    while u >= cdf and k < cap:
        k += 1
        p *= mean / k
        cdf += p
    return k


@dataclass
class RendererConfig:
    width: int = 320                      # px
    height: int = 240                     # px
    fps: float = 30.0                     # frames per second (Hz)
    background_counts: float = 7500.0     # raw counts of the scene at ambient
    background_noise_counts: float = 35.0  # std of the sensor noise (counts)
    core_peak_counts: float = 22000.0     # core peak above background (counts)
    core_sigma_u_px: float = 2.2          # core width (px)
    core_sigma_v_px: float = 3.0          # core height (px)
    halo_counts: float = 2500.0           # halo amplitude (counts)
    halo_radius_px: float = 5.0           # halo scale (px); falls as (1 + (r/r0)^2)^-1.5
    peak_jitter: float = 0.08             # relative frame-to-frame flicker of the core
    glow_counts: float = 1600.0           # fresh bead just behind the arc (counts)
    glow_decay_mm: float = 12.0           # bead glow decay with distance behind the arc (mm)
    glow_sigma_px: float = 2.0            # bead glow width (px)
    part_glow_counts: float = 600.0       # part glow at hotness 1 (counts), below the trail
    spatter_per_frame: float = 0.8        # mean spatter droplets per arc-on frame
    spatter_radius_px: float = 35.0       # spread of the spatter around the arc (px)
    dropout_probability: float = 0.01     # a frame not delivered
    arc_invisible_probability: float = 0.01  # an arc-on frame without a visible arc
    saturation_counts: int = 65535
    reflection_fraction: float = 0.0      # the pool's mirror image of the arc: its peak / the arc's (0: none)
    saturation_probability: float = 0.0   # an arc-on frame whose core saturates the sensor (a bright flash)
    saturation_gain: float = 3.0          # such a core's peak / the sensor's range (clipped: a wide plateau)

    def __setattr__(self, name: str, value) -> None:
        # a version per change: the core's copy of the scene parameters (Renderer._core_scene) follows a
        # field set after the renderer was made (a test or a fault turning an effect on or off)
        object.__setattr__(self, name, value)
        object.__setattr__(self, "_version", getattr(self, "_version", 0) + 1)


def pinhole_projector(fx: float = A320_FX, fy: float = A320_FY, cx: float = A320_CX,
                      cy: float = A320_CY) -> Projector:
    """Ideal pinhole, pixel centres at integer (u, v) = (column, row)."""

    def project(p_C: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(p_C, dtype=float))
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.c_[fx * p[:, 0] / z + cx, fy * p[:, 1] / z + cy]
        uv[z <= 0] = np.nan
        return uv

    return project


def camera_model_projector(camera_model) -> Projector:
    """The projection the daemon uses: ``arcloop.core.CameraModel.project`` (pinhole + distortion)."""

    def project(p_C: np.ndarray) -> np.ndarray:   # one core call for all the points (NaN rows behind it)
        return camera_model.project_points(np.atleast_2d(np.asarray(p_C, dtype=float)))

    return project


def camera_model_from_cell(camera_cfg):
    """``arcloop.core.CameraModel`` of a cell config's ``camera:`` section (the daemon's model)."""
    from arcloop import core

    c = camera_cfg
    return core.CameraModel(fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy, distortion=list(c.distortion), width=c.width,
                            height=c.height, X_FC=np.asarray(c.hand_eye_matrix(), float))


class CellCameraView:
    """Where the camera sees the arc, from the joint states through the cell's kinematics.

    X_WT(q_robot) (torch TCP) and X_WF(q_camera) (MA1440 flange) from ``arcloop.core.forward_kinematics``
    (world poses), X_WC = X_WF X_FC (camera),
    the arc point is the TCP moved ``arc_offset_mm`` along the torch axis (tool z), and a point
    p_W is seen at p_C = X_CW p_W. Frames: W world (= MA2010 base), F flange, C camera.
    """

    def __init__(self, cell_model, camera_model, arc_offset_mm: float = 0.0) -> None:
        from arcloop import core

        self._core = core
        self.cell = cell_model
        self.camera = camera_model
        self.arc_offset_mm = arc_offset_mm
        self.X_FC = np.asarray(camera_model.X_FC, float)

    def X_WT(self, q_robot: np.ndarray) -> np.ndarray:
        return self._core.forward_kinematics(self.cell, "ma2010", q_robot, "tool")

    def X_WC(self, q_camera: np.ndarray) -> np.ndarray:
        return self._core.forward_kinematics(self.cell, "ma1440", q_camera, "flange") @ self.X_FC

    def arc_point_W(self, q_robot: np.ndarray) -> np.ndarray:
        X = self.X_WT(q_robot)
        return X[:3, 3] + self.arc_offset_mm * X[:3, 2]

    def scene(self, t_ns: int, q_robot: np.ndarray, q_camera: np.ndarray, arc_on: bool,
              trail_W: np.ndarray | None = None, hotness: float = 1.0, job_line: int = -1, layer: int = -1) -> Scene:
        """The scene of one instant; ``trail_W`` (N, 3): the bead just deposited, newest first."""
        X_CW = np.linalg.inv(self.X_WC(q_camera))
        p_W = self.arc_point_W(q_robot)
        p_C = X_CW[:3, :3] @ p_W + X_CW[:3, 3]
        if trail_W is None or len(trail_W) == 0:
            trail_C, dist = np.zeros((0, 3)), np.zeros(0)
        else:
            tw = np.asarray(trail_W, float)
            trail_C = tw @ X_CW[:3, :3].T + X_CW[:3, 3]
            steps = np.linalg.norm(np.diff(np.vstack([p_W, tw]), axis=0), axis=1)
            dist = np.cumsum(steps)
        return Scene(int(t_ns), bool(arc_on), p_C, trail_C, dist, hotness, job_line, layer)


@dataclass
class Scene:
    """What the camera sees at one instant (camera frame C, mm)."""

    t_ns: int
    arc_on: bool
    p_C_arc: np.ndarray                                   # (3,) the arc point
    p_C_trail: np.ndarray = dc_field(default_factory=lambda: np.zeros((0, 3)))  # (N, 3) bead behind the arc
    trail_distance_mm: np.ndarray = dc_field(default_factory=lambda: np.zeros(0))  # (N,) behind the arc
    hotness: float = 1.0
    job_line: int = -1
    layer: int = -1
    p_C_mirror: np.ndarray | None = None                  # (3,) the arc mirrored about the surface (reflection)


@dataclass
class RenderedFrame:
    pixels: np.ndarray          # (height, width) uint16
    t_ns: int
    index: int
    flags: int
    job_line: int
    layer: int
    arc_uv: np.ndarray | None   # where the arc was drawn (px), None if not visible
    delivered: bool             # False: a dropout (not published)
    #: the message the core drew the frame into (``pixels`` is a read-only view of it), None: encode
    encoded: bytes | None = None

    def message(self) -> bytes:
        if self.encoded is not None:
            return self.encoded
        return encode_frame(self.pixels, self.t_ns, self.index, self.job_line, self.layer, self.flags)


class Renderer:
    """Draws frames; one instance per camera (holds the frame counter and the random stream)."""

    BACKENDS = ("auto", "core", "python")

    def __init__(self, config: RendererConfig | None = None, projector: Projector | None = None,
                 seed: int = 0, backend: str = "auto") -> None:
        self.config = config or RendererConfig()
        c = self.config
        if not (1 <= c.width <= 4096 and 1 <= c.height <= 4096) or c.fps <= 0:
            raise ValueError(f"renderer: bad size {c.width}x{c.height} or fps {c.fps}")
        if backend not in self.BACKENDS:
            raise ValueError(f"renderer: backend must be one of {', '.join(self.BACKENDS)}, got {backend!r}")
        self._raster = None
        if backend in ("auto", "core"):
            try:
                from arcloop import core

                self._raster = core.IrRasterizer(c.width, c.height)
                self._header_size = int(core.FRAME_HEADER_SIZE)
                self._scene_of: tuple[int, int] | None = None   # (config, its version) _scene was made from
                self._scene = None
                if int(core.IR_SCENE_UNIFORMS) != IR_SCENE_UNIFORMS:
                    raise AttributeError(f"core.IR_SCENE_UNIFORMS {core.IR_SCENE_UNIFORMS} != {IR_SCENE_UNIFORMS}")
            except (ImportError, AttributeError) as e:   # a core built before the rasterizer
                if backend == "core":
                    raise ValueError(f"renderer: backend 'core' needs arcloop.core.IrRasterizer ({e})") from None
                log.warning("renderer: arcloop.core has no IrRasterizer (%s): the NumPy reference draws", e)
        #: "core" (C++) or "python" (the NumPy reference): what draws the frames
        self.backend = "core" if self._raster is not None else "python"
        self.project = projector or pinhole_projector()
        self.rng = np.random.default_rng(seed)
        self.index = 0
        self._u = np.arange(c.width, dtype=np.float32)[None, :]
        self._v = np.arange(c.height, dtype=np.float32)[:, None]
        # Sensor noise: a bank of pre-drawn background frames, one picked per frame (drawing 77k
        # normals per frame was most of the render time; the repeat is invisible to the tracker).
        self._backgrounds = [
            (c.background_counts + self.rng.normal(0.0, c.background_noise_counts, (c.height, c.width))).astype(np.float32)
            for _ in range(32)]
        if self._raster is not None:   # the core draws onto its own copies (render_message)
            self._raster.set_backgrounds(np.stack(self._backgrounds), float(c.saturation_counts))

    def _blob(self, img: np.ndarray, u0: float, v0: float, amp: float, su: float, sv: float, halo: float = 0.0,
              r0: float = 1.0, reach: float = 4.0) -> None:
        c = self.config
        rad = int(max(su, sv) * reach + (r0 * 6 if halo else 0)) + 2
        ul, ur = max(int(u0) - rad, 0), min(int(u0) + rad + 1, c.width)
        vl, vr = max(int(v0) - rad, 0), min(int(v0) + rad + 1, c.height)
        if ul >= ur or vl >= vr:
            return
        du = self._u[:, ul:ur] - u0
        dv = self._v[vl:vr, :] - v0
        patch = amp * np.exp(-0.5 * ((du / su) ** 2 + (dv / sv) ** 2))
        if halo:
            patch = patch + halo * (1.0 + (du * du + dv * dv) / (r0 * r0)) ** -1.5
        img[vl:vr, ul:ur] += patch

    def render(self, scene: Scene) -> RenderedFrame:
        """One frame of ``scene`` (advances the frame index). The frame's random draws are one call
        (``IR_SCENE_UNIFORMS`` uniforms with fixed roles, arcloop/camera/ir_scene.h); the core decides and
        draws the frame from them in one call, the reference (:meth:`decide`) in Python."""
        c = self.config
        idx = self.index
        self.index += 1
        uni = self.rng.random(IR_SCENE_UNIFORMS)
        uv = self.project(np.asarray(scene.p_C_arc, float).reshape(1, 3))[0]
        u, v = float(uv[0]), float(uv[1])   # Python floats: the scalar math below is cheaper on them
        mu = mv = math.nan
        if c.reflection_fraction > 0 and scene.p_C_mirror is not None:
            muv = self.project(np.asarray(scene.p_C_mirror, float).reshape(1, 3))[0]
            mu, mv = float(muv[0]), float(muv[1])
        trail = self._trail_blobs(scene)
        if self.backend == "core":
            # decided and drawn straight into the frame message: the pixels outside the blobs' box are the
            # held background's, copied; no uint16 array and no second copy into the message
            encoded, visible, delivered, flags = self._raster.render_scene(
                self._scene_params(), uni, u, v, mu, mv, float(scene.hotness), bool(scene.arc_on),
                _NO_BLOBS if not trail else np.asarray(trail, dtype=float), int(scene.t_ns), idx, int(scene.job_line),
                int(scene.layer))
            pixels = np.frombuffer(encoded, np.uint16, offset=self._header_size).reshape(c.height, c.width)
        else:
            k_background, visible, delivered, blobs = self.decide(uni, u, v, mu, mv, float(scene.hotness),
                                                                  bool(scene.arc_on), trail)
            flags = (FLAG_ARC_ON if scene.arc_on else 0) | (FLAG_ARC_VISIBLE if visible else 0)
            encoded = None
            pixels = self.draw(self._backgrounds[k_background], blobs)
        arc_uv = np.array([u, v]) if visible else None
        return RenderedFrame(pixels, int(scene.t_ns), idx, flags, scene.job_line, scene.layer, arc_uv, bool(delivered),
                             encoded)

    def _scene_params(self):
        """The core's scene parameters (core.IrScene) of this renderer's config as it is now (made again only
        when the config changed: RendererConfig counts its changes)."""
        c = self.config
        key = (id(c), c._version)
        if key != self._scene_of:
            from arcloop import core

            self._scene = core.IrScene(**{k: float(getattr(c, k)) for k in core.IR_SCENE_FIELDS})
            self._scene_of = key
        return self._scene

    def _trail_blobs(self, scene: Scene) -> list[tuple[float, ...]]:
        """The bead trail cooling behind the arc: one blob per trail point on the sensor."""
        c = self.config
        if not scene.p_C_trail.size:
            return []
        tuv = self.project(scene.p_C_trail)
        heat = c.glow_counts * np.exp(-np.asarray(scene.trail_distance_mm, float) / c.glow_decay_mm)
        # the trail is a line: scale each blob by its share of the line so the peak is glow_counts
        if len(tuv) > 1:
            step = np.hypot(*np.diff(tuv, axis=0).T)
            step = np.append(step, step[-1] if step.size else 1.0)
            heat = heat * np.clip(np.nan_to_num(step) / (np.sqrt(2 * np.pi) * c.glow_sigma_px), 0.0, 1.0)
        s = float(c.glow_sigma_px)
        return [(float(tu), float(tv), float(a), s, s, 0.0, 1.0, 3.0) for (tu, tv), a in zip(tuv, heat)
                if np.isfinite(tu) and np.isfinite(tv) and a > 20]

    def decide(self, uniforms: np.ndarray, u: float, v: float, mu: float, mv: float, hotness: float, arc_on: bool,
               trail: list[tuple[float, ...]]) -> tuple[int, bool, bool, list[tuple[float, ...]]]:
        """The reference of the core's decisions (arcloop/camera/ir_scene.h, the same arithmetic): (background
        index, arc visible, delivered, blobs in drawing order) of a frame from its uniforms, the arc's (u, v)
        and its mirror's (mu, mv) on the sensor (px; NaN: not there), the part's hotness and the arc's state.
        Blob rows: u0, v0, amp, sigma_u, sigma_v, halo, halo_radius, reach."""
        c = self.config
        uni = [float(x) for x in uniforms]
        n_bg = len(self._backgrounds)
        k_background = min(int(uni[0] * n_bg), n_bg - 1)
        blobs: list[tuple[float, ...]] = []
        uv_ok = math.isfinite(u) and math.isfinite(v)
        # part glow: a broad, faint warm region around the work (scales with hotness)
        if uv_ok and c.part_glow_counts > 0:
            blobs.append((u, v + 6.0, c.part_glow_counts * min(max(hotness, 0.0), 2.0), 18.0, 10.0, 0.0, 1.0, 3.0))
        blobs += trail
        visible = arc_on and uni[1] >= c.arc_invisible_probability and uv_ok
        if visible:
            z = math.sqrt(-2.0 * math.log(1.0 - uni[2])) * math.cos(2.0 * math.pi * uni[3])   # Box-Muller
            peak = c.core_peak_counts * (1.0 + c.peak_jitter * z)
            if c.saturation_probability > 0 and uni[4] < c.saturation_probability:
                peak = c.saturation_counts * c.saturation_gain
            if c.reflection_fraction > 0 and math.isfinite(mu) and math.isfinite(mv):
                # drawn first: under the arc where the two overlap; the pool's surface flickers too
                amp = min(peak, c.core_peak_counts) * c.reflection_fraction * (0.5 + uni[5])
                blobs.append((mu, mv, amp, c.core_sigma_u_px * 1.3, c.core_sigma_v_px * 0.8, 0.0, 1.0, 4.0))
            blobs.append((u, v, peak, c.core_sigma_u_px, c.core_sigma_v_px, c.halo_counts, c.halo_radius_px, 4.0))
            for k in range(poisson_by_inversion(c.spatter_per_frame, uni[6], IR_SCENE_MAX_SPATTER)):
                a, b, size, bright = uni[8 + 4 * k:12 + 4 * k]
                r = c.spatter_radius_px * math.sqrt(a) + 8.0
                ang = 2.0 * math.pi * b
                su = 0.4 + 0.3 * size
                blobs.append((u + r * math.cos(ang), v + r * math.sin(ang), peak * (0.5 + 0.6 * bright), su, su, 0.0,
                              1.0, 3.0))
        delivered = uni[7] >= c.dropout_probability
        return k_background, visible, delivered, blobs

    def draw(self, background: np.ndarray, blobs: list[tuple[float, ...]], backend: str | None = None) -> np.ndarray:
        """The uint16 frame: ``background`` (float32 counts) plus ``blobs`` (rows u0, v0, amp, sigma_u, sigma_v,
        halo, halo_radius, reach) in order, clipped to the sensor's range; by this renderer's backend or the
        one named ("core", "python")."""
        c = self.config
        use = backend or self.backend
        if use == "core":
            if self._raster is None:
                raise ValueError("renderer: no arcloop.core.IrRasterizer in this build")
            table = np.asarray(blobs, dtype=float).reshape(-1, 8)
            return self._raster.render(background, table, float(c.saturation_counts))
        img = background.copy()
        for row in blobs:
            # float64 scalars: the reference's patches are float64 (NumPy promotes its float32 pixel grids)
            u0, v0, amp, su, sv, halo, r0, reach = (np.float64(x) for x in row)
            self._blob(img, u0, v0, amp, su, sv, halo=halo, r0=r0, reach=reach)
        return np.clip(img, 0, c.saturation_counts).astype(np.uint16)

    def frames(self, scenes: Callable[[float], Scene], duration_s: float, t0_s: float = 0.0) -> Iterator[RenderedFrame]:
        """Frames at the configured rate for ``duration_s`` of scene time (``scenes(t_s)``)."""
        n = int(np.floor(duration_s * self.config.fps + 1e-9))
        for k in range(n):
            yield self.render(scenes(t0_s + k / self.config.fps))


class FramePublisher:
    """Publishes rendered frames on ``arcloop/<cell>/camera/frame`` (dropouts are not sent)."""

    def __init__(self, session, cell: str, block: bool = False) -> None:
        import zenoh

        from arcloop.bus.keys import Keys

        self.key = Keys(cell).camera_frame
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._pub = session.declare_publisher(self.key, congestion_control=cc)
        self.sent = 0
        self.dropped = 0

    def publish(self, frame: RenderedFrame) -> bool:
        if not frame.delivered:
            self.dropped += 1
            return False
        self._pub.put(frame.message())
        self.sent += 1
        return True

    def close(self) -> None:
        if self._pub is not None:
            self._pub.undeclare()
            self._pub = None

    def __enter__(self) -> "FramePublisher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_camera(renderer: Renderer, publisher: FramePublisher, scenes: Callable[[float], Scene], duration_s: float,
               real_time: bool = False, time_scale: float = 1.0) -> int:
    """Renders and publishes for ``duration_s`` of scene time; paced to the clock if ``real_time``
    (``time_scale`` > 1 runs faster than real time). Returns the frames sent."""
    start = time.monotonic()
    for k, frame in enumerate(renderer.frames(scenes, duration_s)):
        if real_time:
            due = start + (k / renderer.config.fps) / time_scale
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        publisher.publish(frame)
    return publisher.sent
