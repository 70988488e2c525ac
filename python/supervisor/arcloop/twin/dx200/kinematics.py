"""The emulator's kinematics, all from ``arcloop.core`` and the cell URDF: the TCP path length that times
a linear move, and the torch moving on a straight line (``MOVL`` / ``SMOVL``).

Frames (docs/frames.md): W the world (= the MA2010 base), T the torch TCP, S the D500B table. A
coordinated RB1 + ST1 move (V relative to the part) is measured and interpolated in the table frame:
X_ST = X_WS(q_s)^-1 X_WT(q_r). Positions in mm, joints in rad.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from arcloop import core

#: signature of a segment-length function: (robot_q0, robot_q1, station_q0, station_q1) [rad] -> mm,
#: called with the keyword ``coordinated=True`` for a MOVL of a coordinated RB1,ST1 group (V relative to
#: the part: the length is then measured in the table frame).
SegmentLength = Callable[..., float]


class CellKinematics:
    """The cell model (``core.CellModel``) and the poses the emulator needs from it."""

    def __init__(self, model: core.CellModel) -> None:
        self.model = model

    @classmethod
    def from_urdf(cls, urdf_path: str | Path | None = None) -> CellKinematics:
        """From ``urdf_path`` (default: the repository's ``urdf/cell.urdf``); raises if it cannot be loaded."""
        if urdf_path is None:
            from arcloop.util.paths import URDF_DIR
            urdf_path = URDF_DIR / "cell.urdf"
        return cls(core.CellModel.from_urdf_file(str(urdf_path)))

    def X_WT(self, robot_q: np.ndarray) -> np.ndarray:
        """The torch TCP in the world (4x4, mm)."""
        return np.asarray(core.forward_kinematics(self.model, "ma2010", np.asarray(robot_q, float), "tool"))

    def X_WFrame(self, station_q: np.ndarray, coordinated: bool) -> np.ndarray:
        """The frame a move is measured in: the table S for a coordinated move, else the world."""
        if not coordinated or not self.model.has("d500b"):
            return np.eye(4)
        return np.asarray(core.forward_kinematics(self.model, "d500b", np.asarray(station_q, float), "tool"))

    def torch_pose(self, robot_q: np.ndarray, station_q: np.ndarray, coordinated: bool) -> np.ndarray:
        """The torch TCP in the move's frame (4x4, mm)."""
        return np.linalg.inv(self.X_WFrame(station_q, coordinated)) @ self.X_WT(robot_q)

    def segment_length(self, rq0: np.ndarray, rq1: np.ndarray, sq0: np.ndarray, sq1: np.ndarray,
                       coordinated: bool = False) -> float:
        """The straight distance (mm) the torch TCP moves between both ends, in the move's frame
        (a :data:`SegmentLength`)."""
        p0 = self.torch_pose(rq0, sq0, coordinated)[:3, 3]
        p1 = self.torch_pose(rq1, sq1, coordinated)[:3, 3]
        return float(np.linalg.norm(p1 - p0))


@dataclass(frozen=True)
class LinearMove:
    """A MOVL / SMOVL prepared for TCP-linear interpolation: both end poses in the move's frame."""
    coordinated: bool
    X0: np.ndarray
    X1: np.ndarray


class TcpLinearPath:
    """Cartesian-linear interpolation of MOVL / SMOVL steps: the torch TCP moves on the straight line
    between the step's end poses (orientation by slerp, ``core.interpolate_pose``), joints from the core's
    IK seeded with the previous tick's joints. Coordinated steps interpolate the torch pose relative to the
    table. Where IK fails the caller falls back to joint interpolation for that tick (``ik_failures``)."""

    def __init__(self, kinematics: CellKinematics) -> None:
        self.kinematics = kinematics
        self.ik_failures = 0

    def prepare(self, rq0: np.ndarray, rq1: np.ndarray, sq0: np.ndarray, sq1: np.ndarray,
                coordinated: bool) -> LinearMove:
        k = self.kinematics
        return LinearMove(coordinated, k.torch_pose(rq0, sq0, coordinated), k.torch_pose(rq1, sq1, coordinated))

    def at(self, move: LinearMove, s: float, station_q: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        """Robot joints (rad) with the torch a fraction ``s`` along the move, the table at ``station_q``;
        None where the IK fails."""
        # interpolate_pose, the table's pose (X_WFrame) and one IK attempt in one core call (the clock's hot path)
        q = core.tcp_linear_joints(self.kinematics.model, move.X0, move.X1, float(s), station_q, move.coordinated,
                                   q_seed)
        if q is None:
            self.ik_failures += 1
        return q
