"""The emulator's per-tick state packet, encoded by the core from the joint angles.

The packet layout (34 little-endian int32 words) and its arithmetic have one owner, the C++ codec
(``arcloop.dx200.state``; ``Dx200StateFromRad`` in ``dx200_state.h``): pulses = rint(deg x pulses per
degree), 0.0001 deg = rint(deg x 1e4), the clock word controller time in ms. :class:`PacketEncoder`
hands it the joints and the status words in one call: the same bytes as
``dx_state.encode(state.packet())`` (tests/test_dx200_state_packet.py), 2.3 us a packet against 5.2 us
for the probed-layout Python encoder it replaced (bench/twin_clock_bench.py prints both).
"""
from __future__ import annotations

import numpy as np

from arcloop import core
from arcloop.dx200 import constants as dx


class PacketEncoder:
    """``encode(sim_time, robot_q, robot2_q, station_q, flags, job_line, job_step)`` -> the 136-byte packet
    (joints in rad, time in s; the clock word is controller time in ms)."""

    def __init__(self) -> None:
        self._core = core.Dx200StateEncoder(*(np.asarray(dx.PULSES_PER_DEG[m], float)
                                              for m in ("MA2010", "MA1440", "D500B")))

    def encode(self, sim_time: float, robot_q: np.ndarray, robot2_q: np.ndarray, station_q: np.ndarray,
               flags: int, job_line: int, job_step: int) -> bytes:
        return self._core.encode(sim_time, robot_q, robot2_q, station_q, flags, job_line, job_step)
