"""A synthetic 48-segment circular layer for the DX200 tests.

The torch TCP of the MA2010 traces a horizontal circle of radius 25 mm (the bent tube's D = 50 mm)
with a constant orientation; joints come from a numerical IK (SciPy least squares, seeded from the
previous point) on the stand-in forward kinematics. The chord of each segment is therefore known in
closed form (2 r sin(pi / N)), independent of the emulator's length function.
"""
from __future__ import annotations

import datetime as dt
import math

import numpy as np
from scipy.optimize import least_squares

from arcloop.inform import LayerJob
from arcloop.twin.dx200.emulator import ma2010_torch_pose

RADIUS_MM = 25.0
SEED_Q = np.array([0.1, 0.35, -0.15, 0.05, -0.9, 0.1])


def circle_targets(n: int = 48, radius: float = RADIUS_MM) -> tuple[np.ndarray, np.ndarray]:
    R0, p0 = ma2010_torch_pose(SEED_Q)
    centre = p0 - np.array([radius, 0.0, 0.0])
    ang = np.linspace(0.0, 2 * math.pi, n + 1)
    pts = centre + radius * np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
    return pts, R0


def ik(target: np.ndarray, R_target: np.ndarray, seed: np.ndarray) -> np.ndarray:
    def res(q):
        R, p = ma2010_torch_pose(q)
        return np.concatenate([p - target, 100.0 * (R - R_target).ravel()])
    sol = least_squares(res, seed, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return sol.x


def circular_layer(n: int = 48, speeds: np.ndarray | None = None, name: str = "layer 7 bent tube",
                   station_turn: bool = False) -> tuple[LayerJob, np.ndarray]:
    """(LayerJob, TCP points [n+1, 3]). Speeds default to a smooth 6..12 mm/s profile."""
    pts, R0 = circle_targets(n)
    qs, q = [], SEED_Q.copy()
    for p in pts:
        q = ik(p, R0, q)
        qs.append(q)
    robot_q = np.array(qs)
    k = np.arange(n + 1)
    station_q = np.stack([np.full(n + 1, 0.30), (2 * math.pi * k / n if station_turn else np.zeros(n + 1))], axis=1)
    if speeds is None:
        speeds = 9.0 + 3.0 * np.sin(2 * math.pi * np.arange(n) / n) - 0.04
    approach = robot_q[0] + np.array([0.0, -0.05, 0.05, 0.0, 0.0, 0.0])
    layer = LayerJob(name=name, robot_q=robot_q, station_q=station_q, speeds=np.asarray(speeds, float),
                     weld_condition=216, approach_robot_q=approach, retract_robot_q=approach,
                     date=dt.datetime(2026, 12, 13, 21, 5), comment="layer 7 of 106")
    return layer, pts
