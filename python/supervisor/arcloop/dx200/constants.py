"""DX200 controller constants: the one place for pulses per degree, limits tables and protocol facts.

Everything that is a property of the controller or of the machines as the controller sees them lives
here (DESIGN.md §4 and §5): pulses per degree per axis, the fallback joint-limit table (used only when
no URDF is found; see :mod:`arcloop.joint_limits`), the job-file rules (name length, lines per job,
speed resolution) and the UDP state-packet layout. The C++ side mirrors the packet layout in
``cpp/include/arcloop/dx200_state.h``; ``tests/test_dx200_client.py`` checks both agree byte for byte.

Units: pulses per degree; rad; rad/s; mm/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# ---- machines as the controller's control groups -------------------------------------------------
#: control group -> machine name (the URDF / limits-table key)
GROUP_MACHINE = {"RB1": "MA2010", "RB2": "MA1440", "ST1": "D500B"}

#: pulses per degree of each axis (DESIGN.md §4)
PULSES_PER_DEG: dict[str, tuple[float, ...]] = {
    "MA2010": (1341.380, 1907.674, 1592.889, 1022.862, 980.239, 454.754),
    "MA1440": (1435.350, 1300.317, 1422.222, 969.956, 980.239, 454.754),
    "D500B": (1994.297, 1376.711),
}


@dataclass(frozen=True)
class LimitsRow:
    lower_rad: tuple[float, ...]
    upper_rad: tuple[float, ...]
    velocity_rad_s: tuple[float, ...]


_INF = math.inf
#: fallback joint limits (DESIGN.md §4); the URDFs in urdf/ take precedence (arcloop.joint_limits).
#: MA1440 position limits are not given in DESIGN.md: +-pi on every axis is a placeholder; its velocity
#: limits are copied from the MA2010 as a placeholder too.
LIMITS_TABLE: dict[str, LimitsRow] = {
    "MA2010": LimitsRow(
        lower_rad=(-math.pi, -1.8326, -1.50098, -2.618, -2.356, -3.665),
        upper_rad=(math.pi, 2.7053, 2.79253, 2.618, 1.571, 3.665),
        velocity_rad_s=(3.44, 3.32, 3.67, 7.16, 7.16, 10.65)),
    "MA1440": LimitsRow(
        lower_rad=(-math.pi,) * 6, upper_rad=(math.pi,) * 6,
        velocity_rad_s=(3.44, 3.32, 3.67, 7.16, 7.16, 10.65)),
    "D500B": LimitsRow(lower_rad=(-1.65806, -_INF), upper_rad=(1.65806, _INF), velocity_rad_s=(1.4, 2.8)),
}

# ---- job files -------------------------------------------------------------------------------------
JOB_NAME_MAX_CHARS = 32          #: DX200 job names: up to 32 single-byte characters
JOB_LINES_MAX = 2000             #: lines per job before a layer is split under a parent (about 2000)
SPEED_RESOLUTION_MM_S = 0.1      #: V= resolution (mm/s); V is never 0
V_MAX_MM_S = 1500.0              #: largest V= the controller accepts (9000 cm/min)
VJ_MIN_PERCENT = 0.01            #: VJ= is % of each joint's velocity limit
VJ_MAX_PERCENT = 100.0


def weld_condition_number(feed_ipm: float) -> int:
    """The arc-start condition file number used for ER4043 at a given wire feed (DESIGN.md §5)."""
    return int(round(feed_ipm / 10.0)) + 200


def rad_to_pulses(q_rad: np.ndarray, machine: str) -> np.ndarray:
    """Joint angles (rad, [..., n]) -> controller pulses (int64), rounded to the nearest pulse."""
    ppd = np.asarray(PULSES_PER_DEG[machine])
    return np.rint(np.degrees(np.asarray(q_rad, dtype=float)) * ppd).astype(np.int64)


def pulses_to_rad(pulses: np.ndarray, machine: str) -> np.ndarray:
    """Controller pulses ([..., n]) -> joint angles (rad)."""
    ppd = np.asarray(PULSES_PER_DEG[machine])
    return np.radians(np.asarray(pulses, dtype=float) / ppd)


# ---- the UDP state stream (MotoPlus app, DESIGN.md §5) -------------------------------------------
STATE_PORT = 11000
STATE_WORDS = 34                 #: little-endian int32 words per packet
STATE_BYTES = 4 * STATE_WORDS    #: 136
STATE_RATE_HZ = 250.0            #: packets per second (of controller time)
#: word offsets (start, stop) of each field
STATE_CLOCK = 0                  #: controller clock (ms in the emulator)
STATE_R1_PULSES = (2, 8)
STATE_R2_PULSES = (8, 14)
STATE_S1_PULSES = (14, 16)
STATE_FLAGS = 16
STATE_JOB_LINE = 18
STATE_JOB_STEP = 19
STATE_R1_DEG_E4 = (20, 26)       #: 0.0001 deg
STATE_R2_DEG_E4 = (26, 32)
STATE_S1_DEG_E4 = (32, 34)
#: status flags of word 16
FLAG_STEP = 0x01
FLAG_1_CYCLE = 0x02
FLAG_AUTO = 0x04
FLAG_RUNNING = 0x08
FLAG_HOLD = 0x10
FLAG_SAFETY_SPEED = 0x20
FLAG_TEACH = 0x40
FLAG_PLAY = 0x80
FLAG_COMMAND_REMOTE = 0x100
FLAG_ALARM = 0x200
FLAG_ERROR = 0x400
FLAG_SERVO_ON = 0x800
FLAG_NAMES = {FLAG_STEP: "STEP", FLAG_1_CYCLE: "1_CYCLE", FLAG_AUTO: "AUTO", FLAG_RUNNING: "RUNNING",
              FLAG_HOLD: "HOLD", FLAG_SAFETY_SPEED: "SAFETY_SPEED", FLAG_TEACH: "TEACH", FLAG_PLAY: "PLAY",
              FLAG_COMMAND_REMOTE: "COMMAND_REMOTE", FLAG_ALARM: "ALARM", FLAG_ERROR: "ERROR",
              FLAG_SERVO_ON: "SERVO_ON"}

# ---- the remote command server (Ethernet server, TCP port 80) ------------------------------------
COMMAND_PORT = 80
CONNECT_LINE = "CONNECT Robot_access Keep-Alive:-1\r\n"
COMMANDS = ("SVON", "START", "HOLD", "RESET", "CANCEL", "RSTATS", "RPOSJ", "DELETE")
#: RSTATS reply: two words. Word 1 bits: STEP, 1_CYCLE, AUTO, RUNNING, SAFETY_SPEED, TEACH, PLAY,
#: COMMAND_REMOTE (bit 0..7); word 2 bits: 1 HOLD (pendant), 2 HOLD (external), 3 HOLD (command),
#: 4 ALARM, 5 ERROR, 6 SERVO_ON.
RSTATS1_BITS = ("STEP", "1_CYCLE", "AUTO", "RUNNING", "SAFETY_SPEED", "TEACH", "PLAY", "COMMAND_REMOTE")
RSTATS2_BITS = {1: "HOLD_PENDANT", 2: "HOLD_EXTERNAL", 3: "HOLD_COMMAND", 4: "ALARM", 5: "ERROR", 6: "SERVO_ON"}
FTP_USER = "ftp"
FTP_JOB_DIR = "JOB"
