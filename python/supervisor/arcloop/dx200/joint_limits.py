"""Joint limits of the cell's machines: the one place where they are read.

Source order: the URDFs in ``urdf/`` (a small XML parse, no ROS), else the table in
:mod:`arcloop.dx200.constants`. A URDF file is matched to a machine by its file name containing the
machine name (``ma2010*.urdf``, ``ma1440*.urdf``, ``d500b*.urdf``, case-insensitive); its movable joints
(revolute, continuous, prismatic) are taken in chain order from the root link. If only a cell URDF is
present, joints whose names start with the machine name (e.g. ``ma2010_joint_1``) are used.
A continuous joint has no position limit. Units: rad, rad/s.
"""
from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from arcloop.dx200 import constants as dx

log = logging.getLogger("arcloop.joint_limits")


@dataclass(frozen=True)
class MachineLimits:
    machine: str
    joint_names: tuple[str, ...]
    lower_rad: tuple[float, ...]
    upper_rad: tuple[float, ...]
    velocity_rad_s: tuple[float, ...]
    source: str  #: the URDF path, or "table"

    def __len__(self) -> int:
        return len(self.lower_rad)


def _movable_joints_in_chain(root: ET.Element) -> list[ET.Element]:
    joints = [j for j in root.findall("joint") if j.get("type") in ("revolute", "continuous", "prismatic", "fixed")]
    by_parent: dict[str, list[ET.Element]] = {}
    children = set()
    for j in joints:
        p = j.find("parent")
        c = j.find("child")
        if p is None or c is None:
            continue
        by_parent.setdefault(p.get("link", ""), []).append(j)
        children.add(c.get("link", ""))
    roots = [link for link in by_parent if link not in children]
    out: list[ET.Element] = []
    stack = list(reversed(roots))
    while stack:
        link = stack.pop()
        for j in by_parent.get(link, []):
            if j.get("type") != "fixed":
                out.append(j)
            c = j.find("child")
            stack.append(c.get("link", "") if c is not None else "")
    return out


def _limits_from_joints(machine: str, joints: list[ET.Element], source: str) -> MachineLimits:
    names, lo, hi, vel = [], [], [], []
    table = dx.LIMITS_TABLE.get(machine)
    for i, j in enumerate(joints):
        names.append(j.get("name", f"joint_{i + 1}"))
        lim = j.find("limit")
        if j.get("type") == "continuous" or lim is None:
            lo.append(-math.inf)
            hi.append(math.inf)
        else:
            lo.append(float(lim.get("lower", "-inf")))
            hi.append(float(lim.get("upper", "inf")))
        v = float(lim.get("velocity", "nan")) if lim is not None else math.nan
        if not math.isfinite(v) or v <= 0:
            v = table.velocity_rad_s[i] if table and i < len(table.velocity_rad_s) else math.inf
        vel.append(v)
    return MachineLimits(machine, tuple(names), tuple(lo), tuple(hi), tuple(vel), source)


def _from_table(machine: str) -> MachineLimits:
    row = dx.LIMITS_TABLE[machine]
    n = len(row.lower_rad)
    return MachineLimits(machine, tuple(f"joint_{i + 1}" for i in range(n)), row.lower_rad, row.upper_rad,
                         row.velocity_rad_s, "table")


def load_machine_limits(urdf_dir: str | Path | None = None) -> dict[str, MachineLimits]:
    """Limits of MA2010, MA1440 and D500B: from ``urdf_dir`` (default: the repository's ``urdf/``; a URDF
    file instead of a folder: that file alone, e.g. the cell config's ``urdf``) if a matching URDF with the
    right number of movable joints exists, else from the table."""
    if urdf_dir is None:
        from arcloop.util.paths import URDF_DIR
        urdf_dir = URDF_DIR
    urdf_dir = Path(urdf_dir)
    files = sorted(urdf_dir.glob("*.urdf")) if urdf_dir.is_dir() else [urdf_dir] if urdf_dir.is_file() else []
    out: dict[str, MachineLimits] = {}
    for machine, ppd in dx.PULSES_PER_DEG.items():
        n = len(ppd)
        found: MachineLimits | None = None
        for f in files:
            try:
                root = ET.parse(f).getroot()
            except (ET.ParseError, OSError) as e:
                log.warning("%s: cannot parse URDF: %s", f, e)
                continue
            chain = _movable_joints_in_chain(root)
            if machine.lower() in f.stem.lower():
                cand = chain
            else:
                cand = [j for j in chain if j.get("name", "").lower().startswith(machine.lower())]
            if len(cand) == n:
                found = _limits_from_joints(machine, cand, str(f))
                if machine.lower() in f.stem.lower():
                    break
        out[machine] = found if found is not None else _from_table(machine)
    return out
