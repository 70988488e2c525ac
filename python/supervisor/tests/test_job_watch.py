"""The job watch's verdicts on scripted controller replies (the real emulator is watched end to end in
test_faults_e2e.py), and the stream watch on a scripted clock."""
from __future__ import annotations

import pytest

from arcloop.dx200 import constants as dx
from arcloop.dx200.client import Dx200Refused, Rstats
from arcloop.loop.job_watch import StreamWatch, watch_job


def _rstats(*flags: str) -> Rstats:
    w1 = sum(1 << b for b, n in enumerate(dx.RSTATS1_BITS) if n in flags)
    w2 = sum(1 << b for b, n in dx.RSTATS2_BITS.items() if n in flags)
    return Rstats(w1, w2)


class Pos:
    def __init__(self, job, line):
        self.job, self.line, self.step = job, line, 0


class Script:
    """A controller whose RSTATS / RJSEQ replies follow a script of (flags, job, line) per poll."""

    def __init__(self, polls, alarm=None, refuse_start=None, before=("P_L011", 57)):
        self.polls = list(polls)
        self.before = Pos(*before)
        self.k = -1
        self.alarm = alarm
        self.refuse_start = refuse_start
        self.sent = []

    def svon(self, on):
        self.sent.append(f"SVON {int(on)}")

    def start(self, name):
        self.sent.append(f"START {name}")
        if self.refuse_start:
            raise Dx200Refused("START", self.refuse_start)

    def rstats(self):
        self.k = min(self.k + 1, len(self.polls) - 1)
        return _rstats(*self.polls[self.k][0])

    def rjseq(self):
        if self.k < 0:
            return self.before        # asked before START
        _, job, line = self.polls[self.k]
        return Pos(job, line)

    def read_alarm(self):
        return self.alarm


RUN = ("RUNNING", "SERVO_ON", "AUTO", "PLAY")
IDLE = ("SERVO_ON", "AUTO", "PLAY")


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


def _watch(script, end_line=57, health=None, timeout_s=60.0):
    clock = FakeClock()
    return watch_job(script, "P_L012", end_line, timeout_s, health, poll_s=0.05, clock=clock, sleep=clock.sleep)


def test_a_job_that_runs_to_its_end_is_ok():
    v = _watch(Script([(RUN, "P_L012", 5), (RUN, "P_L012", 40), (IDLE, "P_L012", 57)]))
    assert v.ok and v.reason is None and v.saw_running and not v.was_running and v.polls == 3
    assert v.evidence == "running seen"


def test_a_job_that_stops_early_says_where():
    v = _watch(Script([(RUN, "P_L012", 5), (IDLE, "P_L012", 31)]))
    assert not v.ok and v.reason == "job P_L012 stopped at line 31 of 57 (its END is line 57)"


def test_an_alarm_is_named_with_its_code():
    v = _watch(Script([(RUN, "P_L012", 5), (("ALARM", "AUTO"), "P_L012", 20)], alarm="4100 OVERRUN(ROBOT)"))
    assert v.reason == "alarm 4100 OVERRUN(ROBOT)" and not v.ok


def test_holds_and_servo_off_are_named():
    assert _watch(Script([(RUN, "P_L012", 5), (("HOLD_PENDANT", "SERVO_ON"), "P_L012", 9)])).reason == \
        "held from the pendant"
    assert _watch(Script([(RUN, "P_L012", 5), (("AUTO",), "P_L012", 9)])).reason.startswith(
        "servo power went off during the job")


def test_a_job_too_short_to_be_seen_running_counts_when_its_cursor_moved_to_its_end():
    v = _watch(Script([(IDLE, "P_L012", 57)]))
    assert v.ok and not v.saw_running and v.evidence == "cursor moved to END"


def test_a_cursor_already_at_the_end_before_start_proves_nothing():
    v = _watch(Script([(IDLE, "P_L012", 57)], before=("P_L012", 57)))
    assert not v.ok and "did not start: RUNNING never rose" in v.reason


def test_a_job_whose_running_never_rises_did_not_start():
    v = _watch(Script([(IDLE, "P_L011", 57)]))
    assert not v.ok and "did not start: RUNNING never rose" in v.reason


def test_a_refused_start_is_a_verdict_not_an_exception():
    v = _watch(Script([(IDLE, "", 0)], refuse_start="ERROR: 2070 servo is off"))
    assert not v.ok and not v.was_running and "refused to start job P_L012: ERROR: 2070" in v.reason


def test_a_health_problem_ends_the_watch_at_once_while_running():
    calls = []

    def health(running):
        calls.append(running)
        return "the daemon is gone" if len(calls) == 2 else None
    v = _watch(Script([(RUN, "P_L012", 5)] * 10), health=health)
    assert v.reason == "the daemon is gone" and v.was_running and v.polls == 2


def test_a_job_that_never_ends_times_out():
    v = _watch(Script([(RUN, "P_L012", 5)]), timeout_s=1.0)
    assert "did not end within 1 s" in v.reason and v.was_running


def test_stream_watch_reports_the_stream_that_stopped():
    clock = FakeClock()
    counts = {"joints": 0, "frames": 0}

    def counters():
        return counts["joints"], counts["frames"]
    w = StreamWatch(counters, timeout_s=2.0, period_s=0.25, clock=clock)
    for _ in range(20):               # 5 s: both streams flow
        counts["joints"] += 100
        counts["frames"] += 10
        assert w(True) is None
        clock.t += 0.25
    for _ in range(7):                # frames stop, joints go on: 1.75 s is within the timeout
        counts["joints"] += 100
        assert w(True) is None
        clock.t += 0.25
    counts["joints"] += 100
    clock.t += 0.5
    msg = w(True)
    assert msg is not None and msg.startswith("no camera frames (the camera is lost) reached the daemon for 2.")
    assert StreamWatch(counters, 2.0, clock=clock)(False) is None   # not running: nothing is expected


def test_a_wake_brings_the_poll_after_the_end_forward_once():
    """The weld's wake (the daemon's heights) replaces the sleep between two polls: a True ends that wait at
    once; after it the watch sleeps its poll_s again (a wake that stays True must not spin the polls). A job
    with a wake has no fast polls, not even in its first fast_s (here 0.25 s, all of the job)."""
    clock = FakeClock()
    waits: list[float] = []

    def wake(s: float) -> bool:
        waits.append(s)
        if len(waits) < 3:
            clock.t += s          # nothing yet: the whole pause passes
            return False
        return True               # the heights are in: poll now (no time passes)

    script = Script([(RUN, "P_L012", 5)] * 3 + [(RUN, "P_L012", 50), (RUN, "P_L012", 56), (IDLE, "P_L012", 57)])
    v = watch_job(script, "P_L012", 57, 60.0, None, poll_s=0.05, clock=clock, sleep=clock.sleep, wake=wake)
    assert v.ok and v.evidence == "running seen" and v.polls == 6
    assert waits == [0.05, 0.05, 0.05]              # woken once; the two pauses after it were sleeps
    assert clock.t == pytest.approx(0.05 * 4)       # 2 whole waits, 0 for the wake, 2 sleeps


def test_without_a_wake_the_watch_sleeps_between_polls_fast_at_first():
    clock = FakeClock()
    slept: list[float] = []

    def sleep(s: float) -> None:
        slept.append(s)
        clock.t += s

    v = watch_job(Script([(RUN, "P_L012", 5), (RUN, "P_L012", 6), (IDLE, "P_L012", 57)]), "P_L012", 57, 60.0,
                  None, poll_s=0.05, clock=clock, sleep=sleep, fast_s=0.001)
    assert v.ok and slept == [0.001, 0.05]     # 1 ms polls within fast_s, then poll_s
