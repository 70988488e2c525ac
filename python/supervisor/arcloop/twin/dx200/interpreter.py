"""The job interpreter of the emulated controller: runs a job's instructions in order over controller time.

Motion steps and ``TIMER T=s`` take the time :mod:`.motion` gives them; ``ARCON`` / ``ARCOF`` raise arc
events; ``CALL JOB:`` runs a child job; ``END`` returns or ends. The job line (NOP = 0) and step follow
in the :class:`~.controller.ControllerState`. A job is loaded whole before it starts (every job it calls,
checked for what the emulator can execute), the way the controller refuses to start a job it cannot run.
All methods are called under the emulator's lock.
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
    for inst in job.instructions:
        if inst.op not in EXECUTABLE_OPS:
            raise Refusal(2110, f"job {name} line {inst.index}: {inst.op} is not supported by the emulator")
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
        self.s.job_name, self.s.job_line, self.s.job_step = job.name, 0, 0

    def stop(self, reason: str | None) -> None:
        """Ends the job (the arc goes off with an arc-off event if it was on)."""
        s = self.s
        if s.arc_on:
            s.arc_on = False
            self.listeners.arc_event(ArcEvent(s.sim_time, False, s.job_name, s.job_line, None))
        s.running = False
        self._stack = []
        self.step = None
        if reason:
            log.warning("job stopped: %s", reason)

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
        guard = 0
        while s.running and not s.hold and self._stack:
            guard += 1
            if guard > self.MAX_INSTRUCTIONS_PER_ADVANCE:
                self.stop("instruction loop without progress")
                s.error = "loop"
                break
            st = self.step
            if st is not None:
                remaining = st.duration - st.elapsed
                avail = t_end - s.sim_time
                if remaining > avail:
                    st.elapsed += avail
                    s.sim_time = t_end
                    s.robot_q, s.station_q = self.planner.joints_at(st, s.robot_q)
                    return
                s.sim_time += max(remaining, 0.0)
                s.robot_q, s.station_q = st.rq1.copy(), st.sq1.copy()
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
                self.step = plan(frame.job, inst, step_no, s.robot_q, s.station_q)
                self.listeners.segment_event(self.step.event("start", s.sim_time))
                continue
            if op in ("ARCON", "ARCOF"):
                s.arc_on = op == "ARCON"
                self.listeners.arc_event(ArcEvent(s.sim_time, s.arc_on, frame.job.name, inst.index, inst.condition))
            elif op == "CALL":
                try:
                    child = load_program(self.store, inst.called_job or "")
                except Refusal as e:
                    self.stop(str(e))
                    s.alarm = f"{e.code} {e.text}"
                    break
                frame.pc += 1
                self._stack.append(_frame(child))
                continue
            elif op == "END":
                self._return()
                continue
            frame.pc += 1
        s.sim_time = t_end

    def _return(self) -> None:
        self._stack.pop()
        if not self._stack:
            self.stop(None)
