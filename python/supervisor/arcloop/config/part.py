"""The part YAML: a closed torch path swept about a rotation axis, its base layer, placement, torch and camera.

Loaded and validated by :func:`load_part`; the planner (:mod:`arcloop.plan.planner`) turns it into a plan.
Units: mm, mm/s, deg (as written in the YAML).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from arcloop.config import schema
from arcloop.config.schema import ConfigError, field
from arcloop.dx200 import constants as dx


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
    feed_ipm: float = field(320.0, doc="Wire feed of the base layer (inch/min): the base is welded at a higher feed "
                                       "than the layers; DESIGN.md gives 4 mm at 5 mm/s but no feed number: 320 is "
                                       "the feed at which the twin's plant deposits 4 mm at 5 mm/s.", min=1.0)
    weld_condition: int | None = field(None, doc="ARCON ASF#(n) of the base layer's job; default: the ER4043 number "
                                                 "of feed_ipm (feed_ipm/10 + 200). The twin reads the feed back from "
                                                 "the number by that rule.", min=1, max=9999)

    def condition(self) -> int:
        """The base layer's arc-start condition file number."""
        return int(self.weld_condition) if self.weld_condition is not None else dx.weld_condition_number(self.feed_ipm)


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


