"""Motion steps of the emulated controller: how long each MOVJ / MOVL / SMOVL / TIMER takes and where
the joints are during it.

- ``MOVJ`` at ``VJ`` % of each joint's velocity limit (the slowest joint sets the time); the station's
  ``+MOVJ`` at its own ``VJ`` (the step ends when both are there).
- A job of the camera robot (``///GROUP1 RB2``, the MA1440): its ``C`` positions are MA1440 pulses and
  its ``MOVJ`` moves ``robot2_q`` at VJ % of the MA1440's limits (the MA2010 and the station stay);
  :func:`~.interpreter.load_program` refuses MOVL / SMOVL of the MA1440 and jobs moving both robots.
- ``MOVL`` / ``SMOVL`` at ``V`` mm/s over the TCP path length (:data:`~.kinematics.SegmentLength`, in the
  table frame for coordinated steps); ``SMOVL``'s station follows the robot's timing.
- Joints move linearly in joint space over a step (no acceleration ramps), except MOVL / SMOVL with a
  :class:`~.kinematics.TcpLinearPath`: the torch then moves on the straight line between the end poses.

Units: s, rad, mm, mm/s; job positions are in pulses (:mod:`arcloop.dx200.constants`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from arcloop.dx200 import constants as dx
from arcloop.dx200.joint_limits import MachineLimits
from arcloop.inform import Instruction, Job
from arcloop.twin.dx200.events import SegmentEvent
from arcloop.twin.dx200.kinematics import LinearMove, SegmentLength, TcpLinearPath

log = logging.getLogger("arcloop.twin.dx200.motion")


@dataclass
class Step:
    """One timed step of a job (a motion or a TIMER); ``elapsed`` advances with controller time."""
    job: str
    line: int
    step: int
    op: str
    duration: float               #: s
    length_mm: float
    speed: float | None           #: V (mm/s) or VJ (%)
    rq0: np.ndarray
    rq1: np.ndarray
    sq0: np.ndarray
    sq1: np.ndarray
    elapsed: float = 0.0
    path: LinearMove | None = None    #: TCP-linear plan of a MOVL / SMOVL (None: joint interpolation)
    r2q0: np.ndarray | None = None    #: MA1440 joints at the start / end of an RB2 step (None: it stays)
    r2q1: np.ndarray | None = None

    @property
    def fraction(self) -> float:
        return self.elapsed / self.duration if self.duration > 0 else 1.0

    def event(self, kind: str, time_s: float) -> SegmentEvent:
        return SegmentEvent(kind, time_s, self.job, self.line, self.step, self.op, self.duration, self.length_mm,
                            self.speed, self.rq0, self.rq1, self.sq0, self.sq1)


def moves_robot2(job: Job) -> bool:
    """Whether the job's robot is the MA1440 (control group RB2 without RB1)."""
    words = {g for grp in job.groups for g in grp}
    return "RB2" in words and "RB1" not in words


class MotionPlanner:
    """Plans the steps of a job from the joints it starts at."""

    def __init__(self, limits: dict[str, MachineLimits], segment_length: SegmentLength,
                 tcp_path: TcpLinearPath | None) -> None:
        self.limits = limits
        self.segment_length = segment_length
        self.tcp_path = tcp_path
        # the last job planned: (it, whether it moves the MA1440, whether a group has several machines); its
        # header read once, not again for every motion instruction of it
        self._groups: tuple[Job, bool, bool] | None = None

    def _job_groups(self, job: Job) -> tuple[bool, bool]:
        """(moves_robot2(job), any control group with several machines) of ``job``."""
        if self._groups is None or self._groups[0] is not job:
            self._groups = (job, moves_robot2(job), any(len(g) > 1 for g in job.groups))
        return self._groups[1], self._groups[2]

    def _target(self, job: Job, name: str) -> tuple[str, np.ndarray]:
        """("robot" | "robot2" | "station", joints in rad) of a position of ``job``."""
        p = job.position(name)
        assert p is not None  # validated
        machine = "D500B" if p.kind == "EC" else "MA1440" if self._job_groups(job)[0] else "MA2010"
        which = {"D500B": "station", "MA1440": "robot2"}.get(machine, "robot")
        return which, dx.pulses_to_rad(np.asarray(p.values, float), machine)

    def _joint_time(self, dq: np.ndarray, vj: float | None, machine: str) -> float:
        if vj is None or vj <= 0:
            return 0.0
        vmax = np.asarray(self.limits[machine].velocity_rad_s[: len(dq)], float)
        return float(np.max(np.abs(dq) / (vmax * vj / 100.0))) if len(dq) else 0.0

    def motion(self, job: Job, inst: Instruction, step_no: int, rq0: np.ndarray, sq0: np.ndarray,
               r2q0: np.ndarray | None = None) -> Step:
        """The step of a motion instruction starting at robot joints ``rq0``, station joints ``sq0`` and
        camera-robot joints ``r2q0`` (needed for an RB2 job)."""
        m = inst.motion
        rq0, sq0 = rq0.copy(), sq0.copy()
        rq1, sq1 = rq0.copy(), sq0.copy()
        robot2, grouped = self._job_groups(job)
        if robot2:
            return self._robot2_motion(job, inst, step_no, rq0, sq0, r2q0)
        for t in m.targets:
            which, q = self._target(job, t)
            if which == "robot":
                rq1 = q
            else:
                sq1 = q
        st_vj = None
        if m.plus is not None:
            for t in m.plus.targets:
                which, q = self._target(job, t)
                if which == "station":
                    sq1 = q
                else:
                    rq1 = q
            st_vj = m.plus.speed if m.plus.speed_tag == "VJ" else None
        length = 0.0
        coordinated = False
        path = None
        if m.op == "MOVJ":
            vj = m.speed
            t_robot = self._joint_time(rq1 - rq0, vj, "MA2010")
            st_speed = st_vj if m.plus is not None else vj   # coordinated "MOVJ C EC VJ=": one speed
            t_station = self._joint_time(sq1 - sq0, st_speed, "D500B")
            duration, speed = max(t_robot, t_station), vj
        else:  # MOVL / SMOVL
            v = m.speed or 0.0
            coordinated = grouped and any(t.startswith("EC") for t in m.targets)
            if self.tcp_path is not None:
                try:
                    path = self.tcp_path.prepare(rq0, rq1, sq0, sq1, coordinated)
                except Exception:  # kinematics refused the poses: joint interpolation for this step
                    log.exception("TCP path of line %d failed; joint interpolation", inst.index)
            if path is not None and self.segment_length == self.tcp_path.kinematics.segment_length:
                # the path's end poses are the ones segment_length measures: its length without them again
                length = float(np.linalg.norm(path.X1[:3, 3] - path.X0[:3, 3]))
            else:
                length = float(self.segment_length(rq0, rq1, sq0, sq1, coordinated=coordinated))
            t_robot = length / v if v > 0 else 0.0
            t_station = 0.0
            if m.plus is not None and m.op == "MOVL" and st_vj is not None:
                t_station = self._joint_time(sq1 - sq0, st_vj, "D500B")
            duration, speed = max(t_robot, t_station), v
        step = Step(job.name, inst.index, step_no, m.op, duration, length, speed, rq0, rq1, sq0, sq1)
        if length > 1e-6:
            step.path = path   # None for a MOVJ: joint interpolation
        return step

    def _robot2_motion(self, job: Job, inst: Instruction, step_no: int, rq: np.ndarray, sq: np.ndarray,
                       r2q0: np.ndarray | None) -> Step:
        """A MOVJ of the MA1440 (load_program lets no other RB2 motion through)."""
        m = inst.motion
        if r2q0 is None:
            raise ValueError(f"job {job.name} line {inst.index}: an RB2 move needs the MA1440's joints")
        r2q0 = np.asarray(r2q0, float).copy()
        r2q1 = r2q0.copy()
        for t in m.targets:
            which, q = self._target(job, t)
            if which == "robot2":
                r2q1 = q
        duration = self._joint_time(r2q1 - r2q0, m.speed, "MA1440")
        return Step(job.name, inst.index, step_no, m.op, duration, 0.0, m.speed, rq, rq.copy(), sq, sq.copy(),
                    r2q0=r2q0, r2q1=r2q1)

    @staticmethod
    def timer(job: Job, inst: Instruction, step_no: int, rq: np.ndarray, sq: np.ndarray,
              r2q0: np.ndarray | None = None) -> Step:
        """A TIMER T=<s> step: the joints hold still."""
        secs = 0.0
        for w in inst.args():
            if w.upper().startswith("T="):
                try:
                    secs = float(w[2:])
                except ValueError:
                    secs = 0.0
        return Step(job.name, inst.index, step_no, "TIMER", max(secs, 0.0), 0.0, None, rq.copy(), rq.copy(),
                    sq.copy(), sq.copy())

    def joints_at(self, st: Step, robot_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(robot, station) joints at ``st.elapsed``; ``robot_q`` (the previous tick's) seeds the IK."""
        f = st.fraction
        station_q = st.sq0 + (st.sq1 - st.sq0) * f
        q = None
        if st.path is not None:
            q = self.tcp_path.at(st.path, f, station_q, robot_q)  # type: ignore[union-attr]
        return (q if q is not None else st.rq0 + (st.rq1 - st.rq0) * f), station_q

    @staticmethod
    def robot2_at(st: Step) -> np.ndarray | None:
        """MA1440 joints at ``st.elapsed`` (linear in joint space), None when the step does not move it."""
        if st.r2q0 is None or st.r2q1 is None:
            return None
        return st.r2q0 + (st.r2q1 - st.r2q0) * st.fraction
