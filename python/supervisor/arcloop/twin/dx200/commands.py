"""What each remote command does to the emulated controller: SVON, START, HOLD, RESET, CANCEL, RSTATS,
RPOSJ, DELETE, RJSEQ, RALARM. The reply is the data the Ethernet server sends back (``0000`` for done); a
refusal raises :class:`~.jobs.Refusal` (sent as ``ERROR: <code> <text>``). Called under the emulator's lock.

- ``HOLD 1``: motion stops mid-step, the arc goes off, the job stays selected (RUNNING off, HOLD_COMMAND
  on); ``HOLD 0`` releases it (and a pendant hold: the emulator has no pendant to release that one);
  ``START`` with no job then resumes, re-striking the arc if it was welding.
- ``SVON 0``: the job stops where it is and the arc goes off.
- ``RJSEQ``: ``NAME,line,step`` of the job executing, or of the one that last executed: after a normal
  end the main job and the line of its END, after a stop the job and line where it stopped.
- ``RALARM``: ``<code> <text>`` of the active alarm, ``0000`` when there is none.
"""
from __future__ import annotations

import time

from arcloop.dx200 import constants as dx
from arcloop.twin.dx200.controller import ControllerState
from arcloop.twin.dx200.interpreter import JobInterpreter, load_program
from arcloop.twin.dx200.jobs import JobStore, Refusal

DONE = "0000"


class Commands:
    def __init__(self, state: ControllerState, interpreter: JobInterpreter, store: JobStore) -> None:
        self.s = state
        self.interpreter = interpreter
        self.store = store

    def handle(self, cmd: str, payload: str) -> str:
        """Executes one command with its payload; returns the data reply or raises Refusal."""
        arg = payload.strip("\r\n ").strip()
        handler = getattr(self, "_" + cmd.lower(), None) if cmd in dx.COMMANDS else None
        if handler is None:
            raise Refusal(3000, f"unknown command {cmd}")
        return handler(arg)

    @staticmethod
    def _switch(cmd: str, arg: str) -> bool:
        if arg not in ("0", "1"):
            raise Refusal(3010, f"{cmd} expects 1 or 0, got {arg!r}")
        return arg == "1"

    def _svon(self, arg: str) -> str:
        s = self.s
        if self._switch("SVON", arg):
            if s.alarm:
                raise Refusal(4010, f"alarm {s.alarm}: RESET first")
            s.servo_on = True
        else:
            s.servo_on = False
            if s.running or self.interpreter.selected:
                self.interpreter.stop("servo off", arc_reason="servo off")
        return DONE

    def _start(self, arg: str) -> str:
        name = arg[:-4] if arg.upper().endswith(".JBI") else arg
        s = self.s
        if s.alarm:
            raise Refusal(4010, f"alarm {s.alarm}: RESET first")
        if s.error:
            raise Refusal(4020, f"error {s.error}: CANCEL first")
        if not s.servo_on:
            raise Refusal(2070, "servo is off")
        if s.held:
            raise Refusal(2080, "hold is on" + (" (pendant)" if s.hold_pendant else ""))
        if s.running:
            raise Refusal(2060, "a job is running")
        if not name:
            if not self.interpreter.selected:
                raise Refusal(2090, "no job selected")
            self.interpreter.resume()
            return DONE
        self.interpreter.select(load_program(self.store, name))
        s.running = True
        s.run_seen, s.started_wall_s = False, time.monotonic()
        return DONE

    def _hold(self, arg: str) -> str:
        on = self._switch("HOLD", arg)
        self.s.hold = on
        if on:
            self.interpreter.hold()   # the job stays selected; START with no name resumes
        else:
            self.s.hold_pendant = False
        return DONE

    def _reset(self, arg: str) -> str:
        self.s.alarm = None
        return DONE

    def _cancel(self, arg: str) -> str:
        self.s.error = None
        return DONE

    def _rstats(self, arg: str) -> str:
        s = self.s
        if s.running:
            s.run_seen = True
        bits1 = {"STEP": False, "1_CYCLE": False, "AUTO": True, "RUNNING": s.running,
                 "SAFETY_SPEED": False, "TEACH": False, "PLAY": True, "COMMAND_REMOTE": True}
        word1 = sum(1 << b for b, n in enumerate(dx.RSTATS1_BITS) if bits1[n])
        bits2 = {"HOLD_PENDANT": s.hold_pendant, "HOLD_EXTERNAL": False, "HOLD_COMMAND": s.hold,
                 "ALARM": s.alarm is not None, "ERROR": s.error is not None, "SERVO_ON": s.servo_on}
        word2 = sum(1 << b for b, n in dx.RSTATS2_BITS.items() if bits2[n])
        return f"{word1},{word2}"

    def _rposj(self, arg: str) -> str:
        rp = dx.rad_to_pulses(self.s.robot_q, "MA2010")
        sp = dx.rad_to_pulses(self.s.station_q, "D500B")
        return ",".join(str(int(x)) for x in (*rp, *sp))

    def _rjseq(self, arg: str) -> str:
        s = self.s
        return f"{s.job_name},{s.job_line},{s.job_step}"

    def _ralarm(self, arg: str) -> str:
        return self.s.alarm or DONE

    def _delete(self, arg: str) -> str:
        name = arg[:-4] if arg.upper().endswith(".JBI") else arg
        if not name:
            raise Refusal(3010, "DELETE expects a job name")
        if self.interpreter.uses(name):
            raise Refusal(2130, f"job {name} is in use")
        if not self.store.delete(name):
            raise Refusal(2090, f"job {name} not found")
        return DONE
