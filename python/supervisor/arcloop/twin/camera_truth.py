"""The twin's true camera chain: what the twin's camera really is, against what the daemon is told.

A real cell's daemon measures heights through a calibrated camera model (intrinsics, distortion, the
hand-eye pose of the camera on the MA1440 flange) and a clock it assumes the camera shares with the
controller; every one of those is a calibration result with an error. The twin draws, per build and
seeded by the build's seed, a TRUE chain from realistic calibration spreads (:class:`CameraSpreads`)
around the configured one (the cell YAML's ``camera:`` section, which the daemon keeps): the renderer
projects the arc through the true intrinsics, distortion and hand-eye, and stamps the frames with the
true camera-to-controller offset. The IR scene effects (spatter, the pool's reflection, flicker,
saturated frames, frame drops, stamp jitter, the arc's rise at the seams) are drawn with it
(:class:`SceneEffects`). Every measurement error of a twin build then comes from this chain
(docs/twin.md, "The camera chain").

Joint encoder quantisation is not drawn: the emulator's state stream and HSES positions are already whole
controller pulses (``arcloop.dx200.constants.rad_to_pulses``), as on the DX200; the truth records the pulse
resolution of each machine.

Units: px, mm, rad (rotations in the JSON also in degrees), s. Frames: F the MA1440 flange, C the camera
(OpenCV: z along the optical axis, x right, y down). ``X_FC_true = X_FC_configured @ dX`` with ``dX`` the
hand-eye error in the camera frame (a rotation by the axis-angle vector ``hand_eye_rotation_error_rad``,
then the translation ``hand_eye_translation_error_mm``).

``DIR/twin_camera_truth.json`` (written atomically) is the record: the configured and the true values,
the spreads they were drawn from, the seed and the overrides. A resumed build reads it back (the same
camera). ``camera_errors = "none"``: the true chain is the configured one and there are no scene effects
(the ideal camera); the explicit overrides (frame drops, time offset) still apply.
"""
from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from arcloop.util.atomic import write_text

log = logging.getLogger("arcloop.twin.camera_truth")

CAMERA_ERRORS = ("drawn", "none")
TRUTH_FILE = "twin_camera_truth.json"
#: a separate stream of the build's seed (the plant and the renderer use the seed itself)
_STREAM = 0x15C


@dataclass
class CameraSpreads:
    """One-sigma calibration errors (and the scene effects' ranges) the true chain is drawn from.

    Sized to what a checkerboard intrinsic calibration (~0.2 px reprojection RMS) and a hand-eye
    calibration of a camera 500 mm from the work give, and to the measurement statistics of the real
    builds (config/twin/plant.yaml ``measurement``: the figures the camera chain must reproduce;
    docs/twin.md has the match)."""

    focal_rel: float = 0.003               #: fx, fy relative error
    principal_px: float = 1.5              #: cx, cy error (px)
    k1: float = 0.01                       #: radial k1 error
    k2_rel: float = 0.02                   #: radial k2, k3 relative errors (the lab's polynomial is over-fitted)
    tangential: float = 2e-4               #: p1, p2 error
    hand_eye_rotation_deg: float = 0.15    #: per axis (deg)
    hand_eye_translation_mm: float = 0.5   #: per axis (mm)
    #: per layer, the camera robot's pose error its encoders do not see (repeatability, mount compliance):
    #: rotation per axis (deg), translation per axis (mm)
    camera_repeat_deg: float = 0.003
    camera_repeat_mm: float = 0.02
    #: camera stamp minus controller time of the same instant: the residual of the camera-to-controller
    #: clock synchronisation (mean, spread; s). A frame paired with joints tau late reads the surface
    #: v x tau away along the travel; the daemon refuses frames more than 20 ms newer than its newest
    #: joint state, so a late camera clock of that size is a lost measurement, not a lag.
    time_offset_mean_s: float = 0.0
    time_offset_s: float = 0.005
    stamp_jitter_s: float = 0.001          #: per-frame stamp jitter (std, s of controller time)
    frame_drop: tuple[float, float] = (0.005, 0.02)          #: per-build drop fraction, uniform range
    spatter_per_frame: tuple[float, float] = (0.5, 1.2)      #: mean droplets per arc-on frame, range
    reflection: tuple[float, float] = (0.10, 0.30)           #: the pool reflection's peak / the arc's, range
    flicker: tuple[float, float] = (0.05, 0.12)              #: relative frame-to-frame arc intensity, range
    saturation_probability: tuple[float, float] = (0.01, 0.04)  #: arc-on frames with a saturated core, range
    #: the arc's bright centre stands higher at the arc start (arc on a cold start) and at the stop (crater
    #: fill) over the layer's first / last segment: mean, std (mm). The real builds' seam biases.
    seam_start_rise_mm: tuple[float, float] = (0.49, 0.08)
    seam_stop_rise_mm: tuple[float, float] = (1.50, 0.15)
    #: the arc's wander: its bright centre moves along the torch axis (arc length, pool oscillation) as a
    #: random process of this std (mm) and correlation time (s), plus a per-frame flutter (std, mm)
    arc_wander_mm: tuple[float, float] = (0.17, 0.02)
    arc_wander_corr_s: float = 0.28
    arc_flutter_mm: tuple[float, float] = (0.17, 0.02)


@dataclass
class SceneEffects:
    """The IR scene effects of one build's camera (what the renderer draws besides the arc)."""

    spatter_per_frame: float = 0.0
    reflection: float = 0.0
    flicker: float = 0.0
    saturation_probability: float = 0.0
    frame_drop: float = 0.0
    stamp_jitter_s: float = 0.0
    seam_start_rise_mm: float = 0.0
    seam_stop_rise_mm: float = 0.0
    arc_wander_mm: float = 0.0
    arc_wander_corr_s: float = 1.0
    arc_flutter_mm: float = 0.0
    camera_repeat_deg: float = 0.0
    camera_repeat_mm: float = 0.0


@dataclass
class CameraValues:
    """One camera chain: intrinsics (px), distortion (OpenCV k1 k2 p1 p2 k3), hand-eye X_FC (4x4, mm) and
    the camera-to-controller time offset (s: stamp minus controller time)."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: list[float]
    X_FC: list[list[float]]
    time_offset_s: float = 0.0

    @property
    def X_FC_array(self) -> np.ndarray:
        return np.asarray(self.X_FC, float)


@dataclass
class CameraTruth:
    """The twin's true camera chain next to the configured one."""

    seed: int
    camera_errors: str
    configured: CameraValues
    true: CameraValues
    scene: SceneEffects
    spreads: CameraSpreads
    hand_eye_rotation_error_rad: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    hand_eye_translation_error_mm: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    overrides: dict[str, float] = field(default_factory=dict)
    pulses_per_degree: dict[str, list[float]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hand_eye_rotation_error_deg"] = [math.degrees(x) for x in self.hand_eye_rotation_error_rad]
        d["encoder_quantisation"] = ("the state stream and HSES positions are whole controller pulses "
                                     "(not drawn: the emulator sends rad_to_pulses of its joints)")
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "<camera truth>") -> "CameraTruth":
        try:
            sp = dict(d["spreads"])
            for f in fields(CameraSpreads):
                if isinstance(f.default, tuple) and f.name in sp:
                    sp[f.name] = tuple(float(x) for x in sp[f.name])
            truth = cls(seed=int(d["seed"]), camera_errors=str(d["camera_errors"]),
                        configured=CameraValues(**d["configured"]), true=CameraValues(**d["true"]),
                        scene=SceneEffects(**d["scene"]), spreads=CameraSpreads(**sp),
                        hand_eye_rotation_error_rad=[float(x) for x in d["hand_eye_rotation_error_rad"]],
                        hand_eye_translation_error_mm=[float(x) for x in d["hand_eye_translation_error_mm"]],
                        overrides={str(k): float(v) for k, v in d.get("overrides", {}).items()},
                        pulses_per_degree={str(k): [float(x) for x in v]
                                           for k, v in d.get("pulses_per_degree", {}).items()})
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{where}: not a twin camera truth record ({type(e).__name__}: {e})") from None
        if truth.camera_errors not in CAMERA_ERRORS:
            raise ValueError(f"{where}: camera_errors: expected one of {', '.join(CAMERA_ERRORS)}, "
                             f"got {truth.camera_errors!r}")
        return truth

    def write(self, path: str | Path) -> Path:
        """Writes the record atomically (temp file, fsync, rename)."""
        return write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def read(cls, path: str | Path) -> "CameraTruth":
        p = Path(path)
        try:
            d = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{p}: cannot read the twin camera truth ({e})") from None
        return cls.from_dict(d, str(p))

    def camera_section(self, camera: dict[str, Any]) -> dict[str, Any]:
        """A cell YAML ``camera:`` mapping (``schema.to_dict``) with the TRUE intrinsics, distortion and
        hand-eye in place of the configured ones (a daemon that knows the twin's true camera; the time
        offset has no key in the daemon's config)."""
        t = self.true
        X = t.X_FC_array
        out = dict(camera)
        out.update({"fx": t.fx, "fy": t.fy, "cx": t.cx, "cy": t.cy, "distortion": list(t.distortion),
                    "hand_eye_rotation": X[:3, :3].tolist(), "hand_eye_translation_mm": X[:3, 3].tolist()})
        return out


def rotation_from_axis_angle(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation by the axis-angle vector ``w`` (rad)."""
    w = np.asarray(w, float)
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)


def configured_values(camera: Any) -> CameraValues:
    """The chain the cell YAML's ``camera:`` section (``CameraConfig``) gives the daemon."""
    return CameraValues(fx=float(camera.fx), fy=float(camera.fy), cx=float(camera.cx), cy=float(camera.cy),
                        distortion=[float(x) for x in camera.distortion],
                        X_FC=[list(map(float, r)) for r in camera.hand_eye_matrix()], time_offset_s=0.0)


def draw_camera_truth(camera: Any, seed: int, camera_errors: str = "drawn", *,
                      frame_drop_fraction: float | None = None, camera_time_offset_s: float | None = None,
                      spreads: CameraSpreads | None = None) -> CameraTruth:
    """The twin's true chain for a build: drawn around ``camera`` (a ``CameraConfig``) from ``spreads``
    with the build's ``seed``; ``camera_errors = "none"``: the configured chain, no scene effects. The
    overrides replace the drawn frame-drop fraction and time offset (in either case)."""
    if camera_errors not in CAMERA_ERRORS:
        raise ValueError(f"camera_errors: expected one of {', '.join(CAMERA_ERRORS)}, got {camera_errors!r}")
    sp = spreads or CameraSpreads()
    cfg = configured_values(camera)
    rng = np.random.default_rng([_STREAM, int(seed)])
    # always draw everything in the same order, so an override or "none" does not shift the other draws
    n = rng.standard_normal(4)
    kd = rng.standard_normal(5)
    w = np.radians(sp.hand_eye_rotation_deg) * rng.standard_normal(3)
    dt = sp.hand_eye_translation_mm * rng.standard_normal(3)
    offset = sp.time_offset_mean_s + sp.time_offset_s * float(rng.standard_normal())
    u = rng.random(5)
    seam = rng.standard_normal(2)
    arc = rng.standard_normal(2)
    lerp = lambda r, x: float(r[0] + (r[1] - r[0]) * x)  # noqa: E731
    if camera_errors == "drawn":
        k = np.asarray(cfg.distortion, float)
        dist = [k[0] + sp.k1 * kd[0], k[1] * (1 + sp.k2_rel * kd[1]), k[2] + sp.tangential * kd[2],
                k[3] + sp.tangential * kd[3], k[4] * (1 + sp.k2_rel * kd[4])]
        dX = np.eye(4)
        dX[:3, :3] = rotation_from_axis_angle(w)
        dX[:3, 3] = dt
        X = cfg.X_FC_array @ dX
        true = CameraValues(fx=cfg.fx * (1 + sp.focal_rel * n[0]), fy=cfg.fy * (1 + sp.focal_rel * n[1]),
                            cx=cfg.cx + sp.principal_px * n[2], cy=cfg.cy + sp.principal_px * n[3],
                            distortion=[float(x) for x in dist], X_FC=X.tolist(), time_offset_s=float(offset))
        scene = SceneEffects(spatter_per_frame=lerp(sp.spatter_per_frame, u[0]), reflection=lerp(sp.reflection, u[1]),
                             flicker=lerp(sp.flicker, u[2]),
                             saturation_probability=lerp(sp.saturation_probability, u[3]),
                             frame_drop=lerp(sp.frame_drop, u[4]), stamp_jitter_s=sp.stamp_jitter_s,
                             seam_start_rise_mm=sp.seam_start_rise_mm[0] + sp.seam_start_rise_mm[1] * float(seam[0]),
                             seam_stop_rise_mm=sp.seam_stop_rise_mm[0] + sp.seam_stop_rise_mm[1] * float(seam[1]),
                             arc_wander_mm=max(0.0, sp.arc_wander_mm[0] + sp.arc_wander_mm[1] * float(arc[0])),
                             arc_wander_corr_s=sp.arc_wander_corr_s,
                             arc_flutter_mm=max(0.0, sp.arc_flutter_mm[0] + sp.arc_flutter_mm[1] * float(arc[1])),
                             camera_repeat_deg=sp.camera_repeat_deg, camera_repeat_mm=sp.camera_repeat_mm)
        rot_err, trans_err = w.tolist(), dt.tolist()
    else:
        true = CameraValues(**{**asdict(cfg)})
        scene = SceneEffects()
        rot_err, trans_err = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    overrides: dict[str, float] = {}
    if frame_drop_fraction is not None:
        scene.frame_drop = overrides["frame_drop_fraction"] = float(frame_drop_fraction)
    if camera_time_offset_s is not None:
        true.time_offset_s = overrides["camera_time_offset_s"] = float(camera_time_offset_s)
    return CameraTruth(seed=int(seed), camera_errors=camera_errors, configured=cfg, true=true, scene=scene,
                       spreads=sp, hand_eye_rotation_error_rad=[float(x) for x in rot_err],
                       hand_eye_translation_error_mm=[float(x) for x in trans_err], overrides=overrides,
                       pulses_per_degree=_pulses_per_degree())


def _pulses_per_degree() -> dict[str, list[float]]:
    try:
        from arcloop.dx200.constants import PULSES_PER_DEG
    except ImportError:   # a core built without the pulse tables
        return {}
    return {m: list(v) for m, v in PULSES_PER_DEG.items()}


def truth_for_build(run_dir: Path, camera: Any, seed: int, camera_errors: str = "drawn", *,
                    frame_drop_fraction: float | None = None,
                    camera_time_offset_s: float | None = None) -> CameraTruth:
    """The build folder's true camera: read back from ``run_dir/twin_camera_truth.json`` when it is there
    (a resumed build keeps its camera), else drawn and written there."""
    path = Path(run_dir) / TRUTH_FILE
    if path.is_file():
        truth = CameraTruth.read(path)
        log.info("twin camera truth read back from %s", path)
        return truth
    truth = draw_camera_truth(camera, seed, camera_errors, frame_drop_fraction=frame_drop_fraction,
                              camera_time_offset_s=camera_time_offset_s)
    truth.write(path)
    return truth
