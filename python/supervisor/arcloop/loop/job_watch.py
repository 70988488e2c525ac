"""Running one job on the controller and deciding whether it really ran: the job watch.

A job counts as done only when the controller was seen RUNNING, then stopped with no alarm, error
or hold bit, servo still on, and its cursor (RJSEQ) on the job's END line. Anything else is a
:class:`JobVerdict` that says what happened in the words an operator uses: ``alarm 4100 ...``,
``held from the pendant``, ``job stopped at line 31 of 57``, ``the daemon is gone``. While the job
runs, a health check of the sequencer (the daemon's liveliness, the state stream and the camera
frames reaching it) is asked every poll; the first problem ends the watch at once, so the caller
stops the robot (HOLD, servo off) within one poll period instead of after the job.

The watch never stops the robot itself: the sequencer does, in one place, on every way out of a
layer (:meth:`arcloop.loop.sequencer.Sequencer.run`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

#: a health check: None while everything needed for the layer holds, else what went wrong
HealthCheck = Callable[[bool], "str | None"]


@dataclass
class JobVerdict:
    """How one job ended on the controller."""

    job: str
    ok: bool                                  #: ran from START to its END line, nothing set
    reason: str | None = None                 #: what happened, for the pause message (None when ok)
    saw_running: bool = False                 #: RUNNING was seen to rise
    evidence: str | None = None               #: how the run was seen: "running seen" or "cursor moved to END"
    was_running: bool = False                 #: the robot was (or may have been) moving when the watch ended
    last_job: str | None = None               #: RJSEQ at the end: job, line, step
    last_line: int | None = None
    end_line: int | None = None               #: the job's END line
    flags: list[str] = field(default_factory=list)   #: RSTATS flags at the end
    polls: int = 0
    wall_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("job", "ok", "reason", "saw_running", "evidence", "was_running", "last_job",
                                              "last_line", "end_line", "flags", "polls", "wall_s")}


def _hold_reason(flags: set[str]) -> str | None:
    if "HOLD_PENDANT" in flags:
        return "held from the pendant"
    if "HOLD_EXTERNAL" in flags:
        return "held by an external hold input"
    if "HOLD_COMMAND" in flags:
        return "held by a HOLD command"
    return None


def watch_job(client: Any, name: str, end_line: int, timeout_s: float, health: HealthCheck | None = None,
              poll_s: float = 0.02, start_grace_s: float = 2.0, clock: Callable[[], float] = time.monotonic,
              sleep: Callable[[float], None] = time.sleep, fast_s: float = 0.25, fast_poll_s: float = 0.001,
              wake: Callable[[float], bool] | None = None) -> JobVerdict:
    """Servo on, START ``name``, then poll RSTATS and RJSEQ until the job ends or something goes wrong.

    ``end_line``: the line of the job's END instruction (NOP = 0). ``health(running)`` is called every
    poll with whether the controller is running. For the first ``fast_s`` after START the controller is
    polled every ``fast_poll_s``: a short job (a camera move, a wait; the twin runs them up to 100x
    faster) must not end between two polls unseen. Controller exceptions (connection lost, refusals)
    propagate: the caller stops the robot and pauses on them too.

    ``wake(s)``: instead of the sleep between two polls, waits up to ``s`` and says True when something
    else saw the job end (the daemon, from the state stream): the next poll comes at once, not up to
    ``poll_s`` later. Once: after it the polls keep their pace. A job whose end a wake announces (the weld
    job) has no fast polls: each is a request to the controller. The verdict is the controller's all the same."""
    from arcloop.dx200.client import Dx200Refused

    announced = wake is not None   # a wake says when the job ends: no fast polls to catch a short one
    v = JobVerdict(job=name, ok=False, end_line=end_line)
    t0 = clock()
    # Where the cursor stood before START: a job too short to be seen running (a camera move or a wait on
    # the twin at 100x: a few ms) still proves it ran when the cursor moves onto its own END line.
    before = client.rjseq()
    already_at_end = (before.job or "").upper() == name.upper() and before.line == end_line
    try:
        client.svon(True)
        client.start(name)
    except Dx200Refused as e:
        v.reason = f"the controller refused to start job {name}: {e.reply}"
        v.wall_s = clock() - t0
        return v
    # START answered: the controller may be moving from here on.
    v.was_running = True
    while True:
        st = client.rstats()
        pos = client.rjseq()
        v.polls += 1
        flags = set(st.flags)
        v.flags = sorted(flags)
        v.last_job, v.last_line = pos.job, pos.line
        running = st.running
        v.saw_running = v.saw_running or running
        problem: str | None = None
        if "ALARM" in flags:
            alarm = None
            try:
                alarm = client.read_alarm()
            except Exception:  # the alarm text is a courtesy: the ALARM bit is the fact
                alarm = None
            problem = f"alarm {alarm}" if alarm else "alarm (the controller did not give its code)"
        elif "ERROR" in flags:
            problem = "controller error (ERROR bit set)"
        elif _hold_reason(flags):
            problem = _hold_reason(flags)
        elif not st.servo_on:
            problem = "servo power went off during the job (emergency stop or safety circuit)"
        elif health is not None:
            problem = health(running)
        if problem is not None:
            v.reason = problem
            v.was_running = running or "HOLD_COMMAND" in flags
            break
        same_job = (pos.job or "").upper() == name.upper()
        if not running and not v.saw_running and same_job and pos.line == end_line and not already_at_end:
            v.evidence = "cursor moved to END"
            v.was_running = False
            v.ok = True
            break
        if not running:
            if v.saw_running:
                v.was_running = False
                if same_job and pos.line == end_line:
                    v.ok = True
                    v.evidence = "running seen"
                else:
                    where = f"line {pos.line} of {end_line}" if same_job else f"job {pos.job} line {pos.line}"
                    v.reason = f"job {name} stopped at {where} (its END is line {end_line})"
                break
            if clock() - t0 > start_grace_s:
                v.was_running = False
                v.reason = f"job {name} did not start: RUNNING never rose within {start_grace_s:g} s of START"
                break
        if clock() - t0 > timeout_s:
            v.reason = f"job {name} did not end within {timeout_s:g} s (still running at line {pos.line})"
            v.was_running = running
            break
        pause = fast_poll_s if not announced and clock() - t0 < fast_s else poll_s
        if wake is None:
            sleep(pause)
        elif wake(pause):
            wake = None
    v.wall_s = clock() - t0
    return v


class StreamWatch:
    """Whether the joint states and the camera frames keep reaching the daemon while a job runs.

    ``counters()`` returns the daemon's (joint_states, frames_in) totals (its status query); a total that
    does not grow for ``timeout_s`` of wall time while the controller runs is a lost stream. The daemon
    is asked at most every ``period_s``."""

    def __init__(self, counters: Callable[[], tuple[int, int]], timeout_s: float, period_s: float = 0.1,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.counters = counters
        self.timeout_s = timeout_s
        self.period_s = period_s
        self.clock = clock
        self._last_ask = -1e9
        self._last: tuple[int, int] | None = None
        self._changed_at = [0.0, 0.0]
        self._running_since: float | None = None

    def __call__(self, running: bool) -> str | None:
        now = self.clock()
        if not running:
            self._running_since = None
            return None
        if self._running_since is None:
            self._running_since = now
            self._changed_at = [now, now]
        if now - self._last_ask < self.period_s:
            return None
        self._last_ask = now
        cur = self.counters()
        if self._last is not None:
            for k in range(2):
                if cur[k] != self._last[k]:
                    self._changed_at[k] = now
        self._last = cur
        names = ("joint states from the controller (the state stream is lost)",
                 "camera frames (the camera is lost)")
        for k in range(2):
            if now - self._changed_at[k] > self.timeout_s:
                return f"no {names[k]} reached the daemon for {now - self._changed_at[k]:.1f} s while the job ran"
        return None
