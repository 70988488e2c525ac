"""The emulator's fast state packet encoder gives the core codec's bytes (the layout's one owner)."""
from __future__ import annotations

import numpy as np

from arcloop.dx200 import state as dx_state
from arcloop.twin.dx200.controller import ControllerState
from arcloop.twin.dx200.state_packet import PacketEncoder


def test_the_fast_encoder_gives_the_cores_bytes_for_any_state():
    enc = PacketEncoder()
    s = ControllerState()
    rng = np.random.default_rng(7)
    for i in range(3000):
        s.sim_time = float(rng.uniform(0.0, 2.2e6))        # past 2^31 ms the clock word wraps
        s.robot_q, s.robot2_q = rng.uniform(-3.1, 3.1, 6), rng.uniform(-3.1, 3.1, 6)
        s.station_q = rng.uniform(-3.1, 3.1, 2)
        if i % 7 == 0:   # joints on a half pulse / half 0.0001 deg: the rounding ties (half to even)
            s.robot_q = np.radians(np.round(np.degrees(s.robot_q) * 1e4) / 1e4 + 0.5e-4)
        s.running, s.arc_on, s.servo_on = bool(i % 2), bool(i % 3), bool(i % 5)
        s.hold, s.alarm = i % 11 == 0, ("4107 OUT OF RANGE" if i % 13 == 0 else None)
        s.job_line, s.job_step = i % 9999, i % 4000
        assert s.packet_bytes(enc) == dx_state.encode(s.packet()), i
    back = dx_state.decode(s.packet_bytes(enc))
    assert back.job_line == s.job_line and back.clock == int(round(s.sim_time * 1000.0)) & 0x7FFFFFFF
