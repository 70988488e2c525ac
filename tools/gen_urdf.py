#!/usr/bin/env python3
"""Writes urdf/{ma2010,ma1440,d500b,cell}.urdf from the facts of docs/process.md, kinematics.

One table per machine below is the single source of the URDFs (which are committed, so
a fresh clone needs no generation step). Run it again after changing a number:

    python3 tools/gen_urdf.py            # writes urdf/*.urdf next to this repo's tools/

Conventions: the URDF is in metres and radians (the C++ API converts to mm). Link and
joint names carry the machine prefix (``ma2010_``, ``ma1440_``, ``d500b_``) so the cell
URDF holds all three; arcloop/kinematics.h finds each machine by these names.
The world frame of the cell is the MA2010 base frame (docs/process.md gives every placement in it).
"""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np


def rpy_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """URDF fixed-axis roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def orthonormalize(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(R)
    out = u @ vt
    assert np.linalg.det(out) > 0
    return out


def f(x: float) -> str:
    s = f"{x:.12f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def origin(xyz_mm, rpy=(0.0, 0.0, 0.0)) -> str:
    xyz = " ".join(f(v / 1000.0) for v in xyz_mm)
    return f'<origin xyz="{xyz}" rpy="{" ".join(f(v) for v in rpy)}"/>'


# ---- MA2010 (welding robot) -----------------------------------------------------------
# Joint axes z, y, -y, -x, -y, -x; offsets before each joint, then the flange [100,0,0].
MA2010 = dict(
    prefix="ma2010",
    axes=[(0, 0, 1), (0, 1, 0), (0, -1, 0), (-1, 0, 0), (0, -1, 0), (-1, 0, 0)],
    offsets=[(0, 0, 0), (150, 0, 0), (0, 0, 760), (1082, 0, 200), (0, 0, 0), (0, 0, 0)],
    flange=(100, 0, 0),
    lower=[-math.pi, -1.8326, -1.50098, -2.618, -2.356, -3.665],
    upper=[math.pi, 2.7053, 2.79253, 2.618, 1.571, 3.665],
    velocity=[3.44, 3.32, 3.67, 7.16, 7.16, 10.65],
)
# Torch TCP on the flange (docs/process.md, kinematics), rotation orthonormalised (the published
# 3-digit matrix is 1e-5 off orthonormal).
R_FT = orthonormalize(np.array([[-0.927, 0, -0.375], [0, -1, 0], [-0.375, 0, 0.927]], float))
p_FT = (-44.37, 0.0, 470.0)

# ---- MA1440 (camera robot) ------------------------------------------------------------
# docs/process.md gives the offsets [155,0,0], [0,0,614], [0,0,200], [640,0,0], [100,0,0]; the
# axes follow the MA2010 (same family). Joint limits and velocities are NOT in docs/process.md:
# placeholders from the manufacturer's data sheet (S +-170, L -90..155, U like the MA2010,
# R +-150, B like the MA2010, T +-200 deg; 210 210 220 435 435 700 deg/s). Verify on the cell.
MA1440 = dict(
    prefix="ma1440",
    axes=[(0, 0, 1), (0, 1, 0), (0, -1, 0), (-1, 0, 0), (0, -1, 0), (-1, 0, 0)],
    offsets=[(0, 0, 0), (155, 0, 0), (0, 0, 614), (0, 0, 200), (640, 0, 0), (0, 0, 0)],
    flange=(100, 0, 0),
    lower=[-2.96706, -1.5708, -1.50098, -2.61799, -2.356, -3.49066],
    upper=[2.96706, 2.70526, 2.79253, 2.61799, 1.571, 3.49066],
    velocity=[3.665, 3.665, 3.840, 7.592, 7.592, 12.217],
)
# Hand-eye placeholder: the camera optical frame C (z along the optical axis, x right,
# y down in the image) 80 mm out of the flange, looking along the flange z. The flame/camera
# model (config) may refine this transform; with the MA1440 posed so the camera sits
# ~500 mm from the torch, this frame looks at the arc (see docs/planner.md).
p_FC = (0.0, 0.0, 80.0)
R_FC = np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], float)  # columns x_C=-y_F, y_C=x_F, z_C=z_F

# ---- D500B positioner -----------------------------------------------------------------
D500B = dict(
    prefix="d500b",
    axes=[(0, -1, 0), (0, 0, -1)],
    offsets=[(0, 0, 380), (0, 0, 150)],
    lower=[-1.65806, None],
    upper=[1.65806, None],
    velocity=[1.4, 2.8],
)
p_ST = (0.0, 0.0, 50.0)  # positioner TCP (table surface) +50 mm in z after the turntable joint

# The flange frame (Yaskawa convention): z out of the flange, x down at the zero pose.
R_6F = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)  # Ry(+90 deg)

# ---- placement in the cell (the MA2010 base frame is the world) --------------------------
X_W_MA1440 = ((2700.0, -340.0, 80.0), (0.0, 0.0, math.pi))  # R = diag(-1,-1,1)
X_W_D500B = ((1651.8, -908.3, -807.2), (0.0, 0.0, 0.0))


def link(name: str) -> str:
    return f'  <link name="{name}"/>\n'


def arm(m: dict, tool: tuple[str, tuple, np.ndarray]) -> str:
    p = m["prefix"]
    out = [link(f"{p}_base_link")]
    parent = f"{p}_base_link"
    for i, (axis, off) in enumerate(zip(m["axes"], m["offsets"]), start=1):
        child = f"{p}_link_{i}"
        out.append(link(child))
        out.append(
            f'  <joint name="{p}_joint_{i}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    {origin(off)}\n    <axis xyz="{" ".join(str(a) for a in axis)}"/>\n'
            f'    <limit lower="{f(m["lower"][i-1])}" upper="{f(m["upper"][i-1])}" effort="0" '
            f'velocity="{f(m["velocity"][i-1])}"/>\n  </joint>\n')
        parent = child
    out.append(link(f"{p}_flange"))
    out.append(fixed(f"{p}_joint_flange", parent, f"{p}_flange", m["flange"], rpy_from_matrix(R_6F)))
    name, p_tool, R_tool = tool
    out.append(link(f"{p}_{name}"))
    out.append(fixed(f"{p}_joint_{name}", f"{p}_flange", f"{p}_{name}", p_tool, rpy_from_matrix(R_tool)))
    return "".join(out)


def positioner(m: dict) -> str:
    p = m["prefix"]
    out = [link(f"{p}_base_link")]
    parent = f"{p}_base_link"
    for i, (axis, off) in enumerate(zip(m["axes"], m["offsets"]), start=1):
        child = f"{p}_link_{i}"
        out.append(link(child))
        lim = m["lower"][i - 1]
        if lim is None:  # the turntable turns endlessly
            kind, limit = "continuous", f'<limit effort="0" velocity="{f(m["velocity"][i-1])}"/>'
        else:
            kind = "revolute"
            limit = (f'<limit lower="{f(m["lower"][i-1])}" upper="{f(m["upper"][i-1])}" effort="0" '
                     f'velocity="{f(m["velocity"][i-1])}"/>')
        out.append(
            f'  <joint name="{p}_joint_{i}" type="{kind}">\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    {origin(off)}\n    <axis xyz="{" ".join(str(a) for a in axis)}"/>\n'
            f'    {limit}\n  </joint>\n')
        parent = child
    out.append(link(f"{p}_table"))
    out.append(fixed(f"{p}_joint_table", parent, f"{p}_table", p_ST))
    return "".join(out)


def fixed(name: str, parent: str, child: str, xyz_mm, rpy=(0.0, 0.0, 0.0)) -> str:
    return (f'  <joint name="{name}" type="fixed">\n    <parent link="{parent}"/>\n'
            f'    <child link="{child}"/>\n    {origin(xyz_mm, rpy)}\n  </joint>\n')


HEADER = ("<?xml version=\"1.0\"?>\n<!-- Generated by tools/gen_urdf.py from docs/process.md, kinematics; "
          "edit the tables there, not this file. Units: m, rad. -->\n")


def main() -> int:
    root = Path(__file__).resolve().parent.parent / "urdf"
    root.mkdir(exist_ok=True)
    ma2010 = arm(MA2010, ("torch_tcp", p_FT, R_FT))
    ma1440 = arm(MA1440, ("camera", p_FC, R_FC))
    d500b = positioner(D500B)
    files = {
        "ma2010.urdf": f'{HEADER}<robot name="ma2010">\n{ma2010}</robot>\n',
        "ma1440.urdf": f'{HEADER}<robot name="ma1440">\n{ma1440}</robot>\n',
        "d500b.urdf": f'{HEADER}<robot name="d500b">\n{d500b}</robot>\n',
    }
    cell = [HEADER, '<robot name="arcloop_cell">\n', link("world"),
            "  <!-- world = the MA2010 base frame -->\n",
            fixed("world_to_ma2010", "world", "ma2010_base_link", (0, 0, 0)),
            fixed("world_to_ma1440", "world", "ma1440_base_link", *X_W_MA1440),
            fixed("world_to_d500b", "world", "d500b_base_link", *X_W_D500B),
            ma2010, ma1440, d500b, "</robot>\n"]
    files["cell.urdf"] = "".join(cell)
    for name, text in files.items():
        tmp = root / (name + ".tmp")
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, root / name)
        print(f"wrote {root / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
