"""The job interpreter of the emulated controller: runs a job's instructions in order over controller time.

Motion steps and ``TIMER T=s`` take the time :mod:`.motion` gives them; ``ARCON`` / ``ARCOF`` raise arc
events; ``CALL JOB:`` runs a child job; ``END`` returns or ends. The job line (NOP = 0) and step follow
in the :class:`~.controller.ControllerState`; they stay after the job (RJSEQ): the main job's ``END``
line after a normal end, the line it stopped at after a stop.

A hold (:meth:`JobInterpreter.hold`) freezes the step under way where it is and puts the arc out; the
job stays selected and :meth:`JobInterpreter.resume` re-strikes the arc (with the last ARCON's
condition) when it was welding. A started or resumed job begins to execute one clock step after START
(a real controller takes tens of milliseconds): the state stream shows RUNNING for every job started,
even one with nothing to move. A stop (:meth:`JobInterpreter.stop`: servo off, alarm, e-stop) ends
the job and puts the arc out. Every arc change is an :class:`~.events.ArcEvent` with its reason.

A job is loaded whole before it starts (every job it calls, checked for what the emulator can execute),
the way the controller refuses to start a job it cannot run. All methods are called under the emulator's
lock.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

from arcloop.inform import Job
from arcloop.twin.dx200.controller import ControllerState
from arcloop.twin.dx200.events import ArcEvent, Listeners, ProgressSample
from arcloop.twin.dx200.jobs import JobStore, Refusal
from arcloop.twin.dx200.motion import MotionPlanner, Step

log = logging.getLogger("arcloop.twin.dx200.interpreter")

#: the instructions the emulator executes (comments and NOP included)
EXECUTABLE_OPS = frozenset({"NOP", "END", "'", "*", "MOVJ", "MOVL", "SMOVL", "ARCON", "ARCOF", "TIMER", "CALL"})
MAX_CALL_DEPTH = 8


def load_program(store: JobStore, name: str, depth: int = 0, seen: tuple[str, ...] = ()) -> Job:
    """Job ``name`` from the store, with every job it calls checked (Refusal 2090..2120 if it cannot run)."""
    if depth > MAX_CALL_DEPTH:
        raise Refusal(2120, f"CALL depth over {MAX_CALL_DEPTH} at {name}")
    job = store.job(name)
    words = {g for grp in job.groups for g in grp}
    if {"RB1", "RB2"} <= words:
        raise Refusal(2110, f"job {name}: moves both robots (RB1 and RB2), not supported by the emulator")
    for inst in job.instructions:
        if inst.op not in EXECUTABLE_OPS:
            raise Refusal(2110, f"job {name} line {inst.index}: {inst.op} is not supported by the emulator")
        if "RB2" in words and inst.op in ("MOVL", "SMOVL"):
            raise Refusal(2110, f"job {name} line {inst.index}: {inst.op} of the MA1440 (RB2) is not supported "
                                f"by the emulator (MOVJ only)")
        if inst.op == "CALL":
            callee = inst.called_job or ""
            if callee.upper() in seen + (name.upper(),):
                raise Refusal(2120, f"job {name} calls {callee} recursively")
            load_program(store, callee, depth + 1, seen + (name.upper(),))
    for p in job.positions:
        if p.rectan:
            raise Refusal(2110, f"job {name}: RECTAN position {p.name} needs IK, not supported by the emulator")
    return job


@dataclass
class _Frame:
    job: Job
    pc: int = 0
    steps: list[int] = field(default_factory=list)   # step number per instruction


def _frame(job: Job) -> _Frame:
    steps, n = [], 0
    for inst in job.instructions:
        if inst.motion is not None:
            n += 1
        steps.append(n)
    return _Frame(job, 0, steps)


class JobInterpreter:
    """Executes the selected job on ``state``; events go to ``listeners``."""

    MAX_INSTRUCTIONS_PER_ADVANCE = 100000

    def __init__(self, state: ControllerState, store: JobStore, planner: MotionPlanner, listeners: Listeners) -> None:
        self.s = state
        self.store = store
        self.planner = planner
        self.listeners = listeners
        self._stack: list[_Frame] = []
        self.step: Step | None = None
        self._welding = False                 # between an ARCON and its ARCOF (the arc re-strikes on resume)
        self._condition: int | None = None    # the last ARCON's ASF# number
        self._starting = False                # START given: the next clock step only starts the job

    @property
    def selected(self) -> bool:
        """Whether a job is selected (running or held)."""
        return bool(self._stack)

    def uses(self, name: str) -> bool:
        """Whether job ``name`` is selected or one of the jobs it has called."""
        return any(f.job.name.upper() == name.upper() for f in self._stack)

    def select(self, job: Job) -> None:
        """Selects ``job`` from its first line (START then sets running)."""
        self._stack = [_frame(job)]
        self.step = None
        self._welding, self._condition = False, None
        self._starting = True
        self.s.job_name, self.s.job_line, self.s.job_step = job.name, 0, 0

    def _arc_off(self, reason: str) -> None:
        s = self.s
        if s.arc_on:
            s.arc_on = False
            fraction = self.step.fraction if self.step is not None else 0.0
            self.listeners.arc_event(ArcEvent(s.sim_time, False, s.job_name, s.job_line, None, reason, fraction))

    def stop(self, reason: str | None, arc_reason: str = "stop") -> None:
        """Ends the job where it is (the arc goes off with an arc-off event of ``arc_reason`` if it was
        on); the job's name and line stay in the state (RJSEQ)."""
        s = self.s
        self._arc_off(arc_reason)
        s.running = False
        self._stack = []
        self.step = None
        self._welding = self._starting = False
        if reason:
            log.warning("job stopped: %s", reason)

    def hold(self) -> None:
        """Motion stops where it is (the step under way keeps its elapsed time), the arc goes off; the
        job stays selected. The caller sets the hold flag."""
        self.s.running = False
        self._arc_off("hold")

    def resume(self) -> None:
        """Runs the held job on from where it stopped; the arc re-strikes if it was welding."""
        s = self.s
        s.running = True
        self._starting = True
        if self._welding and not s.arc_on:
            s.arc_on = True
            fraction = self.step.fraction if self.step is not None else 0.0
            self.listeners.arc_event(ArcEvent(s.sim_time, True, s.job_name, s.job_line, self._condition, "resume",
                                              fraction))

    def dwell_remaining(self) -> float | None:
        """Controller seconds left of the step under way when it is a dwell (a TIMER with the arc off, the
        job running, not held), else None: the only time in which the controller does nothing but count."""
        st, s = self.step, self.s
        if st is None or st.op != "TIMER" or s.arc_on or not s.running or s.held or self._starting:
            return None
        return st.duration - st.elapsed

    def progress(self) -> ProgressSample | None:
        """The sample of the step that runs now, or None."""
        st, s = self.step, self.s
        if st is None or not s.running:
            return None
        return ProgressSample(s.sim_time, st.job, st.line, st.step, st.fraction, s.robot_q.copy(), s.station_q.copy(),
                              s.arc_on)

    def advance(self, dt: float) -> None:
        """Advances controller time by ``dt`` (s), executing instructions exactly in order."""
        s = self.s
        t_end = s.sim_time + dt
        if self._starting and s.running:
            self._starting = False    # this step starts the job: RUNNING goes out before anything executes
            if s.arc_on:              # a resumed weld: the arc burns while the job restarts
                s.motion_arc_s += dt
            s.sim_time = t_end
            return
        guard = 0
        while s.running and not s.held and self._stack:
            guard += 1
            if guard > self.MAX_INSTRUCTIONS_PER_ADVANCE:
                self.stop("instruction loop without progress")
                s.error = "loop"
                break
            st = self.step
            if st is not None:
                remaining = st.duration - st.elapsed
                avail = t_end - s.sim_time
                if st.op != "TIMER" or s.arc_on:   # motion, or a TIMER with the arc on (a crater fill)
                    s.motion_arc_s += max(min(remaining, avail), 0.0)
                if remaining > avail:
                    st.elapsed += avail
                    s.sim_time = t_end
                    s.robot_q, s.station_q = self.planner.joints_at(st, s.robot_q)
                    r2 = self.planner.robot2_at(st)
                    if r2 is not None:
                        s.robot2_q = r2
                    return
                s.sim_time += max(remaining, 0.0)
                s.robot_q, s.station_q = st.rq1.copy(), st.sq1.copy()
                if st.r2q1 is not None:
                    s.robot2_q = st.r2q1.copy()
                self.step = None
                self._stack[-1].pc += 1
                self.listeners.segment_event(st.event("end", s.sim_time))
                continue
            frame = self._stack[-1]
            if frame.pc >= len(frame.job.instructions):
                self._return()
                continue
            inst = frame.job.instructions[frame.pc]
            step_no = frame.steps[frame.pc]
            s.job_name, s.job_line, s.job_step = frame.job.name, inst.index, step_no
            op = inst.op
            if inst.motion is not None or op == "TIMER":
                plan = self.planner.motion if inst.motion is not None else self.planner.timer
                self.step = plan(frame.job, inst, step_no, s.robot_q, s.station_q, s.robot2_q)
                # a listener may hold or stop the job here (the twin's faults): the loop checks again
                self.listeners.segment_event(self.step.event("start", s.sim_time))
                continue
            if op in ("ARCON", "ARCOF"):
                s.arc_on = self._welding = op == "ARCON"
                if op == "ARCON":
                    self._condition = inst.condition
                self.listeners.arc_event(ArcEvent(s.sim_time, s.arc_on, frame.job.name, inst.index, inst.condition,
                                                  op))
            elif op == "CALL":
                try:
                    child = load_program(self.store, inst.called_job or "")
                except Refusal as e:
                    self.raise_alarm(f"{e.code} {e.text}")
                    break
                frame.pc += 1
                self._stack.append(_frame(child))
                continue
            elif op == "END":
                self._return()
                continue
            frame.pc += 1
        if s.arc_on and t_end > s.sim_time:   # the arc on with no step under way (the loop stopped)
            s.motion_arc_s += t_end - s.sim_time
        s.sim_time = t_end

    def raise_alarm(self, text: str) -> None:
        """An alarm ("<code> <text>"): ALARM set, the job stops, the servo goes off."""
        s = self.s
        s.alarm = text
        self.stop(f"alarm {text}", arc_reason="alarm")
        s.servo_on = False

    def _return(self) -> None:
        self._stack.pop()
        if not self._stack:
            self.stop(None, arc_reason="end")
