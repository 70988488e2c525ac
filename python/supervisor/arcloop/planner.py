"""The angled-layer planner: from a part and a process model to every layer's heights, speeds and poses.

A part is a closed torch path (a circle or a polyline from a CSV) in the part frame P, swept about a
rotation axis by a total angle (DESIGN.md section 2). Each layer is the previous one rotated by the
layer angle theta about the axis, so a point at distance r from the axis grows by r sin(theta) per
layer. With the height envelope [dh_min, dh_max] and the path's extent e perpendicular to the axis:

    theta = asin((dh_max - dh_min) / e)        POR = dh_max / tan(theta) - e / 2

(POR, the point of rotation, is the distance from the axis to the middle of the path's extent).

Frames and units (mm, mm/s, rad): the part frame P sits on the positioner table frame S
(``placement``); z_P is the table normal, the base layer's bottom is z_P = 0 and its top
z_P = base thickness. The rotation axis runs along -y_P through (x_c - POR, 0, base thickness),
x_c the middle of the path's x extent, so the +x side grows faster and the part bends towards -x.
Heights ``h_d`` are "flattened" heights above the table (see ``Plan.flatten_height``): the base top
is the base thickness, layer i adds r_k sin(theta) at segment k.

Segment k of a layer is the chord from path point k to point k+1 (point N = point 0: closed path);
per-segment arrays are indexed by k in every layer whatever the direction; ``Plan.traversal`` gives
the order a layer is driven in.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import atomic, schema
from .process import ProcessConfig
from .schema import ConfigError, field

log = logging.getLogger("arcloop.planner")

# IkStatus codes of arcloop.core (kinematics.h).
IK_SOLVED, IK_OUTSIDE_LIMITS, IK_NOT_CONVERGED, IK_INVALID = 0, 1, 2, 3
IK_STATUS_NAMES = {0: "solved", 1: "outside_limits", 2: "not_converged", 3: "invalid_input", -1: "not_computed"}
PLAN_FORMAT = "arcloop-plan-1"


# ---- part config ------------------------------------------------------------------------

@dataclass
class PathConfig:
    kind: str = field("circle", doc="Torch path shape: a circle, or a closed polyline read from `csv`.",
                      choices=("circle", "polyline"))
    diameter_mm: float | None = field(None, doc="Circle diameter (mm), for kind: circle.")
    csv: str | None = field(None, doc="Polyline CSV with columns x_mm,y_mm (part frame, mm), relative to the part "
                                      "YAML; closed implicitly (last point back to the first).")
    segments: int | None = field(None, doc="Segments per layer (one MOVL each): points on the circle, or the polyline "
                                           "resampled to this many equal-length segments (default: its vertices).")

    def validate(self) -> None:
        if self.kind == "circle":
            if self.diameter_mm is None:
                raise ConfigError("diameter_mm: required for a circle path")
            if self.diameter_mm <= 0:
                raise ConfigError(f"diameter_mm: the circle's diameter must be positive, got {self.diameter_mm}")
            if self.segments is None:
                raise ConfigError("segments: required for a circle path (points on the circle)")
        elif self.csv is None:
            raise ConfigError("csv: required for a polyline path")
        if self.segments is not None and self.segments < 3:
            raise ConfigError(f"segments: a closed path needs at least 3 segments, got {self.segments}")


@dataclass
class BaseLayerConfig:
    thickness_mm: float = field(4.0, doc="Thickness of the flat base layer (mm); 0 for no base layer.", min=0.0)
    speed_mm_s: float = field(5.0, doc="Torch speed of the base layer (mm/s); it is deposited at its own feed rate.",
                              min=0.1)


@dataclass
class PlacementConfig:
    offset_mm: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0],
                                   doc="Origin of the part frame P in the table frame S (mm).")
    yaw_deg: float = field(0.0, doc="Rotation of P about the table normal z_S (deg).")

    def validate(self) -> None:
        if len(self.offset_mm) != 3:
            raise ConfigError(f"offset_mm: expected 3 numbers [x, y, z], got {len(self.offset_mm)}")


@dataclass
class TorchConfig:
    standoff_mm: float = field(0.0, doc="TCP offset along the layer normal above the layer's nominal surface (mm).")
    yaw_deg: float = field(0.0, doc="Torch rotation about the vertical from its default heading (deg); the default "
                                    "points the torch x axis horizontally away from the MA2010 base.")


@dataclass
class CameraConfig:
    enabled: bool = field(True, doc="Also pose the MA1440 so its camera watches each layer.")
    distance_mm: float = field(500.0, doc="Camera distance from the layer's path centre (mm).", min=1.0)
    depression_deg: float = field(15.0, doc="Optical axis below the horizontal (deg).", min=-80.0, max=80.0)
    azimuth_deg: float | None = field(None, doc="Horizontal direction from the layer centre to the camera (deg about "
                                                "+z_W); default: towards the MA1440 base.")


@dataclass
class KinematicsConfig:
    enabled: bool = field(True, doc="Compute MA2010 and D500B joints for every segment endpoint.")
    robot_seed_deg: list[float] | None = field(
        None, doc="MA2010 seed (deg, 6) for the first point; default: turned towards the part, torch down.")
    turntable_deg: float = field(0.0, doc="Turntable angle (deg) for the flat layers and the seed of the rest.")

    def validate(self) -> None:
        if self.robot_seed_deg is not None and len(self.robot_seed_deg) != 6:
            raise ConfigError(f"robot_seed_deg: expected 6 angles, got {len(self.robot_seed_deg)}")


@dataclass
class PartConfig:
    name: str = field(doc="Part name.")
    path: PathConfig = field(doc="The closed torch path of one layer, in the part frame (mm).")
    angle_deg: float = field(doc="Total bend: angle the layers sweep about the rotation axis (deg).")
    dh_min_mm: float | None = field(None, doc="Pinned lower end of the height envelope (mm); default: the process "
                                              "model's height at v_max.")
    dh_max_mm: float | None = field(None, doc="Pinned upper end of the height envelope (mm); default: the process "
                                              "model's height at v_min.")
    bend_radius_mm: float | None = field(None, doc="Pin the point of rotation (mm, axis to the middle of the path's "
                                                   "extent) instead of deriving it; the layer angle then follows from "
                                                   "dh_max.")
    alternate_direction: bool = field(True, doc="Reverse the travel direction every layer.")
    base: BaseLayerConfig = field(default_factory=BaseLayerConfig, doc="The flat base layer.")
    placement: PlacementConfig = field(default_factory=PlacementConfig, doc="Where P sits on the positioner table.")
    torch: TorchConfig = field(default_factory=TorchConfig, doc="Torch pose details.")
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig, doc="Joint solutions.")
    camera: CameraConfig = field(default_factory=CameraConfig, doc="Where the MA1440 holds the IR camera.")
    source_dir: str = field("", doc="(set by the loader) directory of the part YAML, for relative paths.")

    def validate(self) -> None:
        if not self.angle_deg > 0:
            raise ConfigError(f"angle_deg: the total bend must be positive, got {self.angle_deg}")
        if self.angle_deg > 180:
            raise ConfigError(f"angle_deg: {self.angle_deg} deg exceeds 180 deg")
        for key in ("dh_min_mm", "dh_max_mm", "bend_radius_mm"):
            v = getattr(self, key)
            if v is not None and v <= 0:
                raise ConfigError(f"{key}: must be positive, got {v}")


def load_part(path: str | Path) -> PartConfig:
    """Loads and validates a part YAML; errors name the file and key."""
    p = Path(path)
    data = schema.read_yaml(p)
    data.setdefault("source_dir", str(p.resolve().parent))
    return schema.from_mapping(PartConfig, data, str(p))


# ---- geometry -----------------------------------------------------------------------------

def _segments_intersect(p1, p2, q1, q2) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def _read_polyline(path: Path) -> np.ndarray:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the polyline: {e.strerror}") from None
    pts = []
    for lineno, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        try:
            x, y = float(row[0]), float(row[1])
        except (ValueError, IndexError):
            if not pts and lineno == 1:
                continue  # header
            raise ConfigError(f"{path}: line {lineno}: expected two numbers x_mm,y_mm, got {row!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ConfigError(f"{path}: line {lineno}: coordinates must be finite")
        pts.append((x, y))
    arr = np.asarray(pts, float).reshape(-1, 2)
    if len(arr) > 1 and np.allclose(arr[0], arr[-1]):
        arr = arr[:-1]
    return arr


def _resample(points: np.ndarray, n: int) -> np.ndarray:
    closed = np.vstack([points, points[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])


def path_points(cfg: PathConfig, source_dir: str = "") -> np.ndarray:
    """The N path points (N, 2) in the part frame (mm), checked: closed, simple, non-degenerate."""
    if cfg.kind == "circle":
        n = int(cfg.segments or 0)
        ang = 2.0 * np.pi * np.arange(n) / n
        pts = 0.5 * float(cfg.diameter_mm) * np.column_stack([np.cos(ang), np.sin(ang)])
    else:
        p = Path(cfg.csv or "")
        if not p.is_absolute():
            p = Path(source_dir) / p
        pts = _read_polyline(p)
        if len(pts) < 3:
            raise ConfigError(f"path.csv: {p}: a closed path needs at least 3 points, got {len(pts)}")
        seg = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
        if np.any(seg < 1e-9):
            k = int(np.argmin(seg))
            raise ConfigError(f"path.csv: {p}: segment {k} has zero length (repeated point)")
        if cfg.segments:
            pts = _resample(pts, int(cfg.segments))
    n = len(pts)
    for i in range(n):
        a1, a2 = pts[i], pts[(i + 1) % n]
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # neighbours through the closing segment
            if _segments_intersect(a1, a2, pts[j], pts[(j + 1) % n]):
                raise ConfigError(f"path: the path intersects itself (segment {i} crosses segment {j})")
    area = 0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
    if abs(area) < 1e-9:
        raise ConfigError("path: the path encloses no area (all points on a line)")
    return pts


def traversal_order(direction: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(point order [n+1], segment order [n]) of a closed path of n segments driven in `direction` (+1/-1)."""
    if direction >= 0:
        return np.arange(n + 1), np.arange(n)
    return np.arange(n, -1, -1), np.arange(n - 1, -1, -1)


def _rot_about_minus_y(angle: float) -> np.ndarray:
    """Rotation by `angle` about -y (turns +x towards +z)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


# ---- the plan -------------------------------------------------------------------------------

@dataclass
class Plan:
    """Every layer's targets and poses. L layers (index 0 = the flat base layer when present), N segments.

    Arrays (mm, mm/s, rad):
      h_d, dh_nom, v_nom [L, N]   desired flattened height above the table, nominal increment, nominal speed
      layer_angle [L]             rotation of the layer about the axis (0 for the base)
      directions [L]              +1: driven from point 0 to N; -1: from point N back to 0
      is_base [L]                 the flat base layer
      path_xy [N, 2]              the path points in the base plane of P
      p_P [L, N+1, 3]             nominal torch TCP positions in P (point N repeats point 0)
      X_PT [L, N+1, 4, 4]         torch poses in P (z_T along gravity, i.e. against the layer normal)
      X_WP [L, 4, 4]              the part frame in the world for the layer's positioner joints
      q_robot [L, N+1, 6]         MA2010 joints per segment endpoint
      q_pos [L, N+1, 2]           D500B joints (tilt, turntable) per segment endpoint
      robot_status [L, N+1]       IkStatus code (0 solved, 1 outside limits, 2 not converged, -1 not computed)
      robot_error_mm [L, N+1]     residual TCP position error of the solution
      positioner_status [L]       IkStatus code of the positioner solution
      gravity_error_deg [L]       angle between the layer's deposition direction and gravity
      joint_speed_ok [L, N]       whether the MA2010 joint speeds needed by segment k stay within the URDF limits
      X_WC [L, 4, 4]              camera pose watching the layer (distance/depression from the part config)
      q_camera [L, 6]             MA1440 joints for X_WC; camera_status [L] its IkStatus code
    """

    part_name: str
    process_name: str
    layer_angle_rad: float
    point_of_rotation_mm: float
    dh_min_mm: float
    dh_max_mm: float
    envelope_source: str
    extent_mm: float
    base_thickness_mm: float
    axis_point_P: np.ndarray
    axis_dir_P: np.ndarray
    path_xy: np.ndarray
    layer_angle: np.ndarray
    directions: np.ndarray
    is_base: np.ndarray
    h_d: np.ndarray
    dh_nom: np.ndarray
    v_nom: np.ndarray
    p_P: np.ndarray
    X_PT: np.ndarray
    X_WP: np.ndarray
    q_robot: np.ndarray
    q_pos: np.ndarray
    robot_status: np.ndarray
    robot_error_mm: np.ndarray
    positioner_status: np.ndarray
    gravity_error_deg: np.ndarray
    joint_speed_ok: np.ndarray
    X_WC: np.ndarray
    q_camera: np.ndarray
    camera_status: np.ndarray
    metadata: dict = dataclasses.field(default_factory=dict)

    _ARRAYS = ("axis_point_P", "axis_dir_P", "path_xy", "layer_angle", "directions", "is_base", "h_d", "dh_nom",
               "v_nom", "p_P", "X_PT", "X_WP", "q_robot", "q_pos", "robot_status", "robot_error_mm",
               "positioner_status", "gravity_error_deg", "joint_speed_ok", "X_WC", "q_camera", "camera_status")

    @property
    def n_layers(self) -> int:
        return int(self.h_d.shape[0])

    @property
    def n_segments(self) -> int:
        return int(self.h_d.shape[1])

    @property
    def n_angled_layers(self) -> int:
        return int(np.count_nonzero(~self.is_base))

    @property
    def reachable(self) -> np.ndarray:
        """[L, N+1] True where the MA2010 reaches the point within limits and the positioner solved."""
        return (self.robot_status == IK_SOLVED) & (self.positioner_status[:, None] == IK_SOLVED)

    def traversal(self, layer: int) -> tuple[np.ndarray, np.ndarray]:
        """(point indices in driving order [N+1], segment indices in driving order [N]) of a layer."""
        return traversal_order(int(self.directions[layer]), self.n_segments)

    def layer_moves(self, layer: int, v: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """A layer in driving order, what a job writer needs: joints of the N+1 endpoints and the speed of
        each of the N moves (``v`` per geometric segment, default v_nom; e.g. the optimiser's speeds)."""
        pts, segs = self.traversal(layer)
        speeds = self.v_nom[layer] if v is None else np.asarray(v, float)
        if speeds.shape != (self.n_segments,):
            raise ValueError(f"v: expected {self.n_segments} speeds (one per segment), got shape {speeds.shape}")
        return {"points": pts, "segments": segs, "q_robot": self.q_robot[layer, pts], "q_pos": self.q_pos[layer, pts],
                "v_mm_s": speeds[segs], "reachable": self.reachable[layer, pts]}

    def flatten_height(self, p_P: np.ndarray) -> np.ndarray:
        """Flattened height (mm above the table) of points in the part frame, shape (..., 3).

        Inverse of the layer construction: a point at distance r from the axis and angle phi above
        the base plane has height base + r * phi * sin(theta) / theta, which is h_d[i, k] for the
        nominal point of layer i, segment k. Points of the base layer (below its top) keep their z.
        """
        p = np.asarray(p_P, float)
        d = p - self.axis_point_P
        x = d[..., 0]
        z = d[..., 2]
        r = np.hypot(x, z)
        phi = np.arctan2(z, x)
        th = self.layer_angle_rad
        h = self.base_thickness_mm + r * phi * (math.sin(th) / th)
        return np.where(z < 0, p[..., 2], h)

    def problems(self, limit: int | None = None) -> list[str]:
        """Human-readable list of unreachable / out-of-limit / too-fast points, by layer and segment."""
        out: list[str] = []
        for i in range(self.n_layers):
            if self.positioner_status[i] not in (IK_SOLVED, -1):
                out.append(f"layer {i}: D500B {IK_STATUS_NAMES.get(int(self.positioner_status[i]))} "
                           f"(deposition direction {self.gravity_error_deg[i]:.3g} deg off gravity)")
            for k in range(self.n_segments + 1):
                s = int(self.robot_status[i, k])
                if s not in (IK_SOLVED, -1):
                    out.append(f"layer {i} point {k}: MA2010 {IK_STATUS_NAMES.get(s, s)} "
                               f"(TCP error {self.robot_error_mm[i, k]:.3g} mm)")
            if self.camera_status[i] not in (IK_SOLVED, -1):
                out.append(f"layer {i}: MA1440 camera pose {IK_STATUS_NAMES.get(int(self.camera_status[i]))}")
            for k in np.flatnonzero(~self.joint_speed_ok[i]):
                out.append(f"layer {i} segment {int(k)}: MA2010 joint speed above its limit at v_nom "
                           f"{self.v_nom[i, k]:.2f} mm/s")
            if limit is not None and len(out) >= limit:
                return out[:limit]
        return out

    def summary(self) -> dict[str, Any]:
        angled = ~self.is_base
        v = self.v_nom[angled] if angled.any() else self.v_nom
        computed = self.robot_status >= 0
        return {
            "part": self.part_name,
            "process": self.process_name,
            "layers": self.n_layers,
            "angled_layers": self.n_angled_layers,
            "base_layers": int(np.count_nonzero(self.is_base)),
            "segments_per_layer": self.n_segments,
            "layer_angle_deg": math.degrees(self.layer_angle_rad),
            "point_of_rotation_mm": self.point_of_rotation_mm,
            "final_angle_deg": math.degrees(float(self.layer_angle[-1])),
            "dh_min_mm": self.dh_min_mm,
            "dh_max_mm": self.dh_max_mm,
            "envelope": self.envelope_source,
            "extent_mm": self.extent_mm,
            "dh_nom_min_mm": float(self.dh_nom[angled].min()) if angled.any() else None,
            "dh_nom_max_mm": float(self.dh_nom[angled].max()) if angled.any() else None,
            "v_nom_min_mm_s": float(v.min()),
            "v_nom_max_mm_s": float(v.max()),
            "final_height_max_mm": float(self.h_d[-1].max()),
            "final_height_min_mm": float(self.h_d[-1].min()),
            "kinematics": bool(computed.any()),
            "unreachable_points": int(np.count_nonzero(computed & (self.robot_status == IK_NOT_CONVERGED))),
            "outside_limits_points": int(np.count_nonzero(computed & (self.robot_status == IK_OUTSIDE_LIMITS))),
            "positioner_failures": int(np.count_nonzero((self.positioner_status != IK_SOLVED)
                                                        & (self.positioner_status >= 0))),
            "too_fast_segments": int(np.count_nonzero(~self.joint_speed_ok)),
            "camera_failures": int(np.count_nonzero((self.camera_status != IK_SOLVED) & (self.camera_status >= 0))),
            "max_gravity_error_deg": float(np.nanmax(self.gravity_error_deg)) if computed.any() else None,
        }

    # ---- files ----
    def save(self, path: str | Path) -> Path:
        """Writes the plan as one .npz (numpy arrays + JSON metadata), atomically."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        scalars = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                   if f.name not in self._ARRAYS and f.name != "metadata"}
        meta = {"format": PLAN_FORMAT, "scalars": scalars, "metadata": self.metadata}
        arrays = {name: np.asarray(getattr(self, name)) for name in self._ARRAYS}
        buf = io.BytesIO()
        np.savez_compressed(buf, meta=np.array(json.dumps(meta)), **arrays)
        atomic.write_bytes(p, buf.getvalue())
        return p

    @classmethod
    def load(cls, path: str | Path) -> "Plan":
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {name: z[name] for name in cls._ARRAYS}
        except (OSError, KeyError, ValueError) as e:
            raise ConfigError(f"{p}: not an arcloop plan file: {e}") from None
        if meta.get("format") != PLAN_FORMAT:
            raise ConfigError(f"{p}: plan format {meta.get('format')!r}, expected {PLAN_FORMAT!r}")
        return cls(**meta["scalars"], **arrays, metadata=meta.get("metadata", {}))

    def write_csv(self, path: str | Path) -> Path:
        """One row per layer and path point (the segment columns describe segment k = point k -> k+1)."""
        p = Path(path)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["layer", "point", "direction", "is_base", "layer_angle_deg", "h_d_mm", "dh_nom_mm", "v_nom_mm_s",
                    "x_P_mm", "y_P_mm", "z_P_mm"] + [f"q_robot_{j + 1}_rad" for j in range(6)]
                   + ["q_pos_1_rad", "q_pos_2_rad", "robot_status", "positioner_status"])
        n = self.n_segments
        for i in range(self.n_layers):
            for k in range(n + 1):
                seg = [f"{self.h_d[i, k]:.6f}", f"{self.dh_nom[i, k]:.6f}", f"{self.v_nom[i, k]:.6f}"] if k < n \
                    else ["", "", ""]
                w.writerow([i, k, int(self.directions[i]), int(self.is_base[i]),
                            f"{math.degrees(self.layer_angle[i]):.6f}"] + seg
                           + [f"{v:.6f}" for v in self.p_P[i, k]] + [f"{v:.9f}" for v in self.q_robot[i, k]]
                           + [f"{v:.9f}" for v in self.q_pos[i, k]]
                           + [int(self.robot_status[i, k]), int(self.positioner_status[i])])
        atomic.write_text(p, buf.getvalue())
        return p


# ---- planning -------------------------------------------------------------------------------

@dataclass
class LayerGeometry:
    """The closed-form part of the plan (no kinematics)."""

    theta: float
    por: float
    dh_min: float
    dh_max: float
    envelope_source: str
    extent: float
    x_axis: float
    n_angled: int


def layer_geometry(part: PartConfig, process: ProcessConfig, pts: np.ndarray) -> LayerGeometry:
    """Layer angle, point of rotation and envelope; raises ConfigError naming the infeasible quantity."""
    model = process.model()
    dh_at_vmax, dh_at_vmin = model.height_bounds(process.v_min_mm_s, process.v_max_mm_s)
    pinned = part.dh_min_mm is not None or part.dh_max_mm is not None
    dh_min = part.dh_min_mm if part.dh_min_mm is not None else dh_at_vmax
    dh_max = part.dh_max_mm if part.dh_max_mm is not None else dh_at_vmin
    source = "pinned by the part" if pinned else f"process speed bounds {process.v_min_mm_s:g}..{process.v_max_mm_s:g} mm/s"
    if not dh_max > dh_min:
        raise ConfigError(f"dh_max_mm: {dh_max:.4g} mm must be above dh_min_mm = {dh_min:.4g} mm: the envelope gives "
                          f"no height ratio to bend with")
    # The envelope must be reachable with the model inside the speed bounds.
    v_for_min, v_for_max = float(model.speed(dh_min)), float(model.speed(dh_max))
    tol = 1e-9
    if v_for_min > process.v_max_mm_s * (1 + tol):
        raise ConfigError(f"dh_min_mm: {dh_min:.4g} mm needs {v_for_min:.3f} mm/s with process {process.name}, above "
                          f"v_max_mm_s = {process.v_max_mm_s:g} mm/s (the model's lowest height is {dh_at_vmax:.4g} mm)")
    if v_for_max < process.v_min_mm_s * (1 - tol):
        raise ConfigError(f"dh_max_mm: {dh_max:.4g} mm needs {v_for_max:.3f} mm/s with process {process.name}, below "
                          f"v_min_mm_s = {process.v_min_mm_s:g} mm/s (the model's highest height is {dh_at_vmin:.4g} mm)")
    x_min, x_max = float(pts[:, 0].min()), float(pts[:, 0].max())
    extent = x_max - x_min
    x_c = 0.5 * (x_min + x_max)
    if part.bend_radius_mm is None:
        if dh_max - dh_min >= extent:
            raise ConfigError(f"dh_max_mm - dh_min_mm = {dh_max - dh_min:.4g} mm is not below the path's extent "
                              f"{extent:.4g} mm: no layer angle gives that height difference")
        theta = math.asin((dh_max - dh_min) / extent)
        por = dh_max / math.tan(theta) - extent / 2.0
    else:
        por = float(part.bend_radius_mm)
        r_in, r_out = por - extent / 2.0, por + extent / 2.0
        if r_in <= 0:
            raise ConfigError(f"bend_radius_mm: {por:g} mm must exceed half the path's extent ({extent / 2:.4g} mm): "
                              f"the rotation axis would cut the path")
        theta = math.atan(dh_max / r_out)
        if r_in * math.sin(theta) < dh_min * (1 - 1e-12):
            raise ConfigError(f"bend_radius_mm: the envelope ratio dh_max/dh_min = {dh_max / dh_min:.4f} cannot cover "
                              f"the ratio of outer to inner radius {r_out / r_in:.4f} (inner side would need "
                              f"{r_in * math.sin(theta):.4g} mm < dh_min {dh_min:.4g} mm)")
    if not theta > 0:
        raise ConfigError("layer angle: zero (dh_max_mm equals dh_min_mm)")
    n_angled = int(math.ceil(math.radians(part.angle_deg) / theta - 1e-9))
    return LayerGeometry(theta=theta, por=por, dh_min=dh_min, dh_max=dh_max, envelope_source=source, extent=extent,
                         x_axis=x_c - por, n_angled=n_angled)


def _default_robot_seed(model, X_WT: np.ndarray) -> np.ndarray:
    """MA2010 seed turned towards the target, arm forward and down, torch pointing down."""
    from . import core

    p = X_WT[:3, 3]
    q1 = math.atan2(p[1], p[0])
    best, best_err = None, math.inf
    for q2 in (0.3, 0.6, 0.9):
        for q3 in (-0.6, -0.3, 0.0, 0.3):
            q5 = -(math.pi / 2 + 0.3844) - (q2 - q3)
            q = np.array([q1, q2, q3, 0.0, q5, 0.0])
            err = np.linalg.norm(core.forward_kinematics(model, "ma2010", q)[:3, 3] - p)
            if err < best_err:
                best, best_err = q, err
    return best


def _default_camera_seed(model, X_WC: np.ndarray) -> np.ndarray:
    """MA1440 seed whose camera lands nearest the wanted pose on a coarse grid."""
    from . import core

    X_WB = model.X_WB("ma1440")
    p_B = np.linalg.solve(X_WB, np.append(X_WC[:3, 3], 1.0))[:3]
    q1 = math.atan2(p_B[1], p_B[0])
    grid = [np.array([q1, q2, q3, q4, q5, q6]) for q2 in (-0.3, 0.2, 0.7) for q3 in (-0.6, 0.0, 0.6)
            for q4 in (0.0,) for q5 in (-1.5, -0.8, -0.2, 0.5) for q6 in (-1.57, 0.0, 1.57)]
    X = core.forward_kinematics(model, "ma1440", np.array(grid))
    pos = np.linalg.norm(X[:, :3, 3] - X_WC[:3, 3], axis=1)
    rot = np.linalg.norm(X[:, :3, :3] - X_WC[:3, :3], axis=(1, 2))
    return grid[int(np.argmin(pos + 300.0 * rot))]


def plan_part(part: PartConfig, process: ProcessConfig, cell_urdf: str | Path | None = None,
              kinematics: bool | None = None, ik_retries: int = 4) -> Plan:
    """Plans every layer of `part` with `process`; joints through the cell URDF (default urdf/cell.urdf).

    Raises ConfigError for infeasible input (naming the quantity); unreachable points do not raise:
    they are flagged in the plan (``Plan.problems()``, ``summary()['unreachable_points']``).
    """
    pts = path_points(part.path, part.source_dir)
    n = len(pts)
    geo = layer_geometry(part, process, pts)
    model = process.model()
    base_t = float(part.base.thickness_mm)
    has_base = base_t > 0
    L = geo.n_angled + (1 if has_base else 0)
    first = 1 if has_base else 0

    layer_angle = np.zeros(L)
    layer_angle[first:] = geo.theta * np.arange(1, geo.n_angled + 1)
    is_base = np.zeros(L, bool)
    is_base[:first] = True
    directions = np.ones(L, int)
    if part.alternate_direction:
        directions[1::2] = -1

    # Per-segment distance to the axis, at the chord midpoints.
    mid = 0.5 * (pts + np.roll(pts, -1, axis=0))
    r_mid = mid[:, 0] - geo.x_axis
    dh_seg = r_mid * math.sin(geo.theta)
    h_d = np.zeros((L, n))
    dh_nom = np.zeros((L, n))
    v_nom = np.zeros((L, n))
    if has_base:
        h_d[0] = base_t
        dh_nom[0] = base_t
        v_nom[0] = part.base.speed_mm_s
    steps = np.arange(1, geo.n_angled + 1)[:, None]
    h_d[first:] = base_t + steps * dh_seg[None, :]
    dh_nom[first:] = dh_seg[None, :]
    v = np.asarray(model.speed(dh_seg), float)
    v_nom[first:] = v[None, :]
    lo, hi = process.v_min_mm_s * (1 - 1e-9), process.v_max_mm_s * (1 + 1e-9)
    if np.any(v < lo) or np.any(v > hi):
        k = int(np.argmin(v)) if np.any(v < lo) else int(np.argmax(v))
        raise ConfigError(f"v_nom: segment {k} needs {v[k]:.3f} mm/s for {dh_seg[k]:.4g} mm, outside the process speed "
                          f"bounds {process.v_min_mm_s:g}..{process.v_max_mm_s:g} mm/s")

    # Nominal torch points in P: layer i = base top rotated by its angle about the axis.
    axis_point = np.array([geo.x_axis, 0.0, base_t])
    p0 = np.column_stack([pts, np.full(n, base_t)])
    p0 = np.vstack([p0, p0[:1]])  # point N = point 0
    p_P = np.zeros((L, n + 1, 3))
    normals = np.zeros((L, 3))
    for i in range(L):
        R = _rot_about_minus_y(layer_angle[i])
        normals[i] = R[:, 2]
        p_P[i] = axis_point + (p0 - axis_point) @ R.T + part.torch.standoff_mm * normals[i]

    # Part frame on the table.
    X_SP = _pose(_rot_z(math.radians(part.placement.yaw_deg)), np.asarray(part.placement.offset_mm, float))

    do_kin = part.kinematics.enabled if kinematics is None else kinematics
    q_robot = np.zeros((L, n + 1, 6))
    q_pos = np.zeros((L, n + 1, 2))
    robot_status = -np.ones((L, n + 1), int)
    robot_err = np.full((L, n + 1), np.nan)
    pos_status = -np.ones(L, int)
    grav_err = np.full(L, np.nan)
    X_WP = np.tile(np.eye(4), (L, 1, 1))
    X_PT = np.zeros((L, n + 1, 4, 4))
    speed_ok = np.ones((L, n), bool)
    X_WC = np.tile(np.eye(4), (L, 1, 1))
    q_camera = np.zeros((L, 6))
    camera_status = -np.ones(L, int)
    urdf_path = None
    if do_kin:
        from . import core
        from .paths import repo_path

        urdf_path = repo_path(cell_urdf or "urdf/cell.urdf")
        cell = core.CellModel.from_urdf_file(str(urdf_path))
        R_SP = X_SP[:3, :3]
        q_seed_pos = np.array([0.0, math.radians(part.kinematics.turntable_deg)])
        q_seed_rob = None if part.kinematics.robot_seed_deg is None else np.radians(part.kinematics.robot_seed_deg)
        vel = np.asarray(cell.limits("ma2010")["velocity"])
        q_seed_cam = None
        for i in range(L):
            qp, info = core.positioner_ik(cell, R_SP @ normals[i], q_seed_pos)
            pos_status[i] = {"solved": 0, "outside_limits": 1, "not_converged": 2}.get(info["status"], 3)
            q_seed_pos = np.asarray(qp)
            q_pos[i] = qp
            X_WS = core.forward_kinematics(cell, "d500b", qp)
            X_WP[i] = X_WS @ X_SP
            up = X_WP[i][:3, :3] @ normals[i]
            grav_err[i] = math.degrees(math.atan2(np.linalg.norm(np.cross(up, [0, 0, 1])), up[2]))
            # Torch: z along gravity, x horizontal, heading away from the robot base (plus yaw).
            centre_W = X_WP[i] @ np.append(p_P[i, :n].mean(axis=0), 1.0)
            heading = math.atan2(centre_W[1], centre_W[0]) + math.radians(part.torch.yaw_deg)
            R_WT = _rot_z(heading) @ np.diag([1.0, -1.0, -1.0])
            X_WT = np.array([_pose(R_WT, (X_WP[i] @ np.append(p, 1.0))[:3]) for p in p_P[i]])
            X_PT[i] = np.linalg.inv(X_WP[i]) @ X_WT
            order, _ = traversal_order(int(directions[i]), n)
            if q_seed_rob is None:
                q_seed_rob = _default_robot_seed(cell, X_WT[order[0]])
            res = core.inverse_kinematics_path(cell, "ma2010", np.ascontiguousarray(X_WT[order]), q_seed_rob,
                                               max_retries=ik_retries)
            q_robot[i, order] = res["q"]
            robot_status[i, order] = res["status"]
            robot_err[i, order] = res["position_error_mm"]
            solved = np.asarray(res["status"]) == IK_SOLVED
            if solved.any():
                q_seed_rob = np.asarray(res["q"])[np.flatnonzero(solved)[0]]
            # Joint speed needed on each segment at its nominal speed.
            seg_len = np.linalg.norm(np.diff(p_P[i], axis=0), axis=1)
            dt = seg_len / v_nom[i]
            dq = np.abs(np.diff(q_robot[i], axis=0))
            speed_ok[i] = np.all(dq <= vel[None, :] * dt[:, None] + 1e-12, axis=1)
            if part.camera.enabled and cell.has("ma1440"):
                target = centre_W[:3]
                if part.camera.azimuth_deg is None:
                    b = cell.X_WB("ma1440")[:3, 3] - target
                    azimuth = math.atan2(b[1], b[0])
                else:
                    azimuth = math.radians(part.camera.azimuth_deg)
                X_WC[i] = core.camera_view_pose(target, part.camera.distance_mm,
                                                math.radians(part.camera.depression_deg), azimuth)
                if q_seed_cam is None:
                    q_seed_cam = _default_camera_seed(cell, X_WC[i])
                qc, cinfo = core.inverse_kinematics(cell, "ma1440", X_WC[i], q_seed_cam)
                camera_status[i] = {"solved": 0, "outside_limits": 1, "not_converged": 2}.get(cinfo["status"], 3)
                q_camera[i] = qc
                if camera_status[i] == IK_SOLVED:
                    q_seed_cam = np.asarray(qc)
        q_pos = np.repeat(q_pos[:, :1, :], n + 1, axis=1)
    else:
        for i in range(L):
            X_PT[i] = np.array([_pose(np.diag([1.0, -1.0, -1.0]), p) for p in p_P[i]])

    plan = Plan(part_name=part.name, process_name=process.name, layer_angle_rad=geo.theta,
                point_of_rotation_mm=geo.por, dh_min_mm=geo.dh_min, dh_max_mm=geo.dh_max,
                envelope_source=geo.envelope_source, extent_mm=geo.extent, base_thickness_mm=base_t,
                axis_point_P=axis_point, axis_dir_P=np.array([0.0, -1.0, 0.0]), path_xy=pts,
                layer_angle=layer_angle, directions=directions, is_base=is_base, h_d=h_d, dh_nom=dh_nom, v_nom=v_nom,
                p_P=p_P, X_PT=X_PT, X_WP=X_WP, q_robot=q_robot, q_pos=q_pos, robot_status=robot_status,
                robot_error_mm=robot_err, positioner_status=pos_status, gravity_error_deg=grav_err,
                joint_speed_ok=speed_ok, X_WC=X_WC, q_camera=q_camera, camera_status=camera_status,
                metadata={"part": schema.to_dict(part), "process": schema.to_dict(process),
                          "cell_urdf": str(urdf_path) if urdf_path else None})
    log.info("planned %s with %s: %d layers x %d segments, theta %.5f deg, POR %.3f mm", part.name, process.name,
             plan.n_layers, n, math.degrees(geo.theta), geo.por)
    return plan
