"""The DX200 UDP state packet, as Python sees it: the C++ codec of ``arcloop/dx200/dx200_state.h``.

The layout (34 little-endian int32 words, 136 bytes) has one owner, the C++ core; this module only
names its binding for the client and the emulator:

- :class:`Dx200State` (``core.Dx200State``): keyword fields (``clock``, ``robot1_pulses``, ``flags``,
  ``job_line``, ``robot1_deg_e4`` ...; the rest zero), ``running`` / ``servo_on``, ``has(flag)``,
  ``flag_names()``, ``robot1_rad()`` / ``robot2_rad()`` / ``station_rad()``.
- :func:`decode` (ValueError on a datagram of another size) and :func:`encode`.
- ``FLAG_*``: the status bits of word 16 from ``core.DX200_FLAGS``; :func:`deg_e4` for the 0.0001 deg words.

Units: joints in controller pulses and in 0.0001 deg; clock in controller ticks (ms in the emulator).
"""
from __future__ import annotations

import numpy as np

from arcloop import core

Dx200State = core.Dx200State
STATE_BYTES: int = core.DX200_STATE_BYTES        #: 136

#: flag name -> bit of word 16, in bit order (STEP, 1_CYCLE, AUTO, RUNNING, HOLD, ... SERVO_ON)
FLAGS: dict[str, int] = dict(core.DX200_FLAGS)
FLAG_NAMES: dict[int, str] = {bit: name for name, bit in FLAGS.items()}
FLAG_AUTO = FLAGS["AUTO"]
FLAG_RUNNING = FLAGS["RUNNING"]
FLAG_HOLD = FLAGS["HOLD"]
FLAG_PLAY = FLAGS["PLAY"]
FLAG_COMMAND_REMOTE = FLAGS["COMMAND_REMOTE"]
FLAG_ALARM = FLAGS["ALARM"]
FLAG_ERROR = FLAGS["ERROR"]
FLAG_SERVO_ON = FLAGS["SERVO_ON"]


def decode(data: bytes) -> Dx200State:
    """One 136-byte datagram -> :class:`Dx200State` (ValueError on another size)."""
    return core.decode_dx200_state(data)


def encode(state: Dx200State) -> bytes:
    """:class:`Dx200State` -> the 136-byte datagram."""
    return core.encode_dx200_state(state)


def deg_e4(q_rad: np.ndarray) -> np.ndarray:
    """rad -> the packet's 0.0001 deg integers (rounded to the nearest)."""
    return np.rint(np.degrees(np.asarray(q_rad, float)) * 1e4).astype(np.int32)
