"""Path geometry of one layer: the closed path's points, its driving order, and the small rotations the planner uses.

Units: mm, rad. Segment k is the chord from path point k to point k+1 (point N = point 0).
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from arcloop.config.part import PathConfig
from arcloop.config.schema import ConfigError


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


def rot_about_minus_y(angle: float) -> np.ndarray:
    """Rotation by `angle` about -y (turns +x towards +z)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


