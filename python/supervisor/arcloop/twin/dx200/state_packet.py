"""The emulator's per-tick state packet, encoded without building a ``core.Dx200State`` each time.

The packet layout (34 little-endian int32 words) has one owner, the C++ codec (``arcloop.dx200.state``).
:class:`PacketEncoder` does not restate it: at construction it encodes probe states through the core's
codec, each field set to values found nowhere else, and reads back which word each field lands in. Per
packet it then fills a list of the 34 words with Python floats and packs it (a NumPy call costs about
a microsecond whatever its size; 14 joints are cheaper as floats): the same bytes as
``dx_state.encode(state.packet())`` (tests/test_dx200_state_packet.py checks them against the core), at
about a quarter of the cost (bench/dx200_clock_bench.py). The rounding is the same arithmetic as :func:`arcloop.dx200.constants.rad_to_pulses` and :func:`arcloop.dx200.state.deg_e4`.
"""
from __future__ import annotations

import math
import struct

import numpy as np

from arcloop.dx200 import constants as dx
from arcloop.dx200 import state as dx_state

#: (field, length) of the packet's fields the emulator fills, in the order of the joint vector below
_JOINT_FIELDS = (("robot1", 6, "MA2010"), ("robot2", 6, "MA1440"), ("station", 2, "D500B"))
_SCALARS = ("clock", "flags", "job_line", "job_step")


def _probe_layout() -> tuple[dict[str, int], np.ndarray, np.ndarray]:
    """(scalar field -> word, word of each joint's pulses, word of each joint's 0.0001 deg), from the core."""
    base = 1_000_000
    kw: dict[str, object] = {}
    value_of: dict[int, tuple[str, int]] = {}
    n = 0
    for name in _SCALARS:
        n += 1
        kw[name] = base + n
        value_of[base + n] = (name, 0)
    for kind in ("pulses", "deg_e4"):
        for machine, count, _ in _JOINT_FIELDS:
            vals = []
            for j in range(count):
                n += 1
                vals.append(base + n)
                value_of[base + n] = (f"{machine}_{kind}", j)
            kw[f"{machine}_{kind}"] = np.array(vals, np.int32)
    words = np.frombuffer(dx_state.encode(dx_state.Dx200State(**kw)), "<i4")
    where: dict[tuple[str, int], int] = {}
    for i, w in enumerate(words):
        if int(w) in value_of:
            where[value_of[int(w)]] = i
    if len(where) != len(value_of):
        raise RuntimeError("the core's DX200 state packet layout did not probe: "
                           f"{len(value_of) - len(where)} fields not found")
    scalars = {name: where[(name, 0)] for name in _SCALARS}
    pulses = np.array([where[(f"{m}_pulses", j)] for m, c, _ in _JOINT_FIELDS for j in range(c)])
    deg = np.array([where[(f"{m}_deg_e4", j)] for m, c, _ in _JOINT_FIELDS for j in range(c)])
    return scalars, pulses, deg


class PacketEncoder:
    """``encode(sim_time, robot_q, robot2_q, station_q, flags, job_line, job_step)`` -> the 136-byte packet
    (joints in rad, time in s; the clock word is controller time in ms). Not thread safe (one word list):
    one per clock."""

    def __init__(self) -> None:
        scalars, i_pulses, i_deg = _probe_layout()
        self._i_clock, self._i_flags = scalars["clock"], scalars["flags"]
        self._i_line, self._i_step = scalars["job_line"], scalars["job_step"]
        ppd = [float(x) for _, _, m in _JOINT_FIELDS for x in dx.PULSES_PER_DEG[m]]
        self._joints = list(zip(i_pulses.tolist(), i_deg.tolist(), ppd))
        self._words = [0] * (dx_state.STATE_BYTES // 4)
        self._struct = struct.Struct(f"<{len(self._words)}i")

    def encode(self, sim_time: float, robot_q: np.ndarray, robot2_q: np.ndarray, station_q: np.ndarray,
               flags: int, job_line: int, job_step: int) -> bytes:
        w = self._words
        q = robot_q.tolist() + robot2_q.tolist() + station_q.tolist()
        # Python floats, the same arithmetic as rad_to_pulses and deg_e4 (math.degrees multiplies by the
        # same 180/pi as np.degrees; round() and np.rint both round half to even): bit-identical words
        for (ip, idg, ppd), x in zip(self._joints, q):
            d = math.degrees(x)
            w[ip] = round(d * ppd)
            w[idg] = round(d * 1e4)
        w[self._i_clock] = round(sim_time * 1000.0) & 0x7FFFFFFF
        w[self._i_flags] = flags
        w[self._i_line] = job_line
        w[self._i_step] = job_step
        return self._struct.pack(*w)
