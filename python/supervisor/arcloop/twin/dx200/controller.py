"""The state of the emulated controller: clock, joints, status flags and the running job's position.

One :class:`ControllerState` per emulator, read and written under the emulator's lock by the job
interpreter, the remote commands and the state stream. :meth:`ControllerState.packet` is what the UDP
state stream sends, :meth:`ControllerState.snapshot` what the twin reads.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from arcloop.dx200 import constants as dx
from arcloop.dx200 import state as dx_state
from arcloop.twin.dx200.events import EmulatorSnapshot
from arcloop.twin.dx200.state_packet import PacketEncoder


@dataclass
class ControllerState:
    sim_time: float = 0.0                                               #: controller time (s)
    robot_q: np.ndarray = field(default_factory=lambda: np.zeros(6))    #: MA2010 joints (rad)
    station_q: np.ndarray = field(default_factory=lambda: np.zeros(2))  #: D500B joints (rad)
    robot2_q: np.ndarray = field(default_factory=lambda: np.zeros(6))   #: MA1440 joints (rad)
    servo_on: bool = False
    running: bool = False
    hold: bool = False             #: HOLD by remote command (RSTATS HOLD_COMMAND)
    hold_pendant: bool = False     #: HOLD from the pendant (RSTATS HOLD_PENDANT; the twin's pendant-hold fault)
    alarm: str | None = None       #: "<code> <text>"; cleared by RESET
    error: str | None = None       #: cleared by CANCEL
    arc_on: bool = False
    job_name: str = ""             #: the job executing, or the one that last executed (RJSEQ)
    job_line: int = 0              #: its line (NOP = 0): after a normal end the main job's END line
    job_step: int = 0              #: its motion step
    #: controller time (s) with a motion step under way or the arc on: what ``speedup_over_real_time``
    #: counts (a TIMER with the arc off -- a dwell, an interpass wait -- and time between jobs are not)
    motion_arc_s: float = 0.0
    #: False from a START until a status read (RSTATS, HSES status) has reported the job running: until
    #: then the twin's dwell clock keeps the usual pace (a job of one long TIMER -- an interpass wait --
    #: must not end, time-compressed, before any poll could see it run; a real one takes its seconds)
    run_seen: bool = True
    started_wall_s: float = 0.0    #: the host's monotonic time of the last START of a job by name

    @property
    def held(self) -> bool:
        """A hold of any source stops motion; the state packet has one HOLD bit for all of them."""
        return self.hold or self.hold_pendant

    def flags(self) -> int:
        """The state packet's status word (a controller in AUTO / PLAY under remote command)."""
        f = dx_state.FLAG_AUTO | dx_state.FLAG_PLAY | dx_state.FLAG_COMMAND_REMOTE
        if self.running:
            f |= dx_state.FLAG_RUNNING
        if self.held:
            f |= dx_state.FLAG_HOLD
        if self.servo_on:
            f |= dx_state.FLAG_SERVO_ON
        if self.alarm:
            f |= dx_state.FLAG_ALARM
        if self.error:
            f |= dx_state.FLAG_ERROR
        return f

    def packet(self) -> dx_state.Dx200State:
        """The current state as a state packet (clock in ms of controller time)."""
        return dx_state.Dx200State(
            clock=int(round(self.sim_time * 1000.0)) & 0x7FFFFFFF,
            robot1_pulses=dx.rad_to_pulses(self.robot_q, "MA2010").astype(np.int32),
            robot2_pulses=dx.rad_to_pulses(self.robot2_q, "MA1440").astype(np.int32),
            station_pulses=dx.rad_to_pulses(self.station_q, "D500B").astype(np.int32),
            flags=self.flags(), job_line=self.job_line, job_step=self.job_step,
            robot1_deg_e4=dx_state.deg_e4(self.robot_q), robot2_deg_e4=dx_state.deg_e4(self.robot2_q),
            station_deg_e4=dx_state.deg_e4(self.station_q))

    def packet_bytes(self, encoder: PacketEncoder) -> bytes:
        """:meth:`packet` encoded (the same 136 bytes as ``dx_state.encode(self.packet())``), cheaply."""
        return encoder.encode(self.sim_time, self.robot_q, self.robot2_q, self.station_q, self.flags(),
                              self.job_line, self.job_step)

    def snapshot(self) -> EmulatorSnapshot:
        """A copy in controller units (rad, s)."""
        return EmulatorSnapshot(self.sim_time, self.running, self.arc_on, self.job_name, self.job_line,
                                self.robot_q.copy(), self.robot2_q.copy(), self.station_q.copy())
