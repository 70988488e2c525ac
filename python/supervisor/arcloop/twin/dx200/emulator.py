"""A DX200 controller emulator that speaks the real protocols: the twin's robot.

Serves, on ``host`` (127.0.0.1 by default):

- **FTP** with user ``ftp`` and the controller's ``JOB`` folder (:mod:`.ftp` over the job store
  :mod:`.jobs`, files in ``jobs_dir``): an uploaded ``.JBI`` is validated with :mod:`arcloop.inform`
  before it is stored; an invalid one is answered ``550 JOB REJECTED ...``.
- **Remote commands** (the Ethernet server on "port 80", here ``command_port``; :mod:`.command_server`,
  :mod:`.commands`): SVON, START, HOLD, RESET, CANCEL, RSTATS, RPOSJ, DELETE, RJSEQ, RALARM.
- **UDP state stream** to ``state_to`` (:mod:`.state_stream`): one packet per 4 ms of *controller* time.
- **HSES** (the High Speed Ethernet Server, UDP 10040 / 10041 on a real DX200; here ``hses_port`` and
  ``hses_file_port``, :mod:`.hses_server`): status, alarms, positions, job select / start, hold, servo,
  cycle, variables and file write / list / delete over the same controller and job store.

Jobs run in the interpreter (:mod:`.interpreter`) with the step timing of :mod:`.motion` and the
kinematics of ``arcloop.core`` (:mod:`.kinematics`). ``time_scale`` > 1 runs faster than real time;
``dwell_time_scale`` runs a dwell (a TIMER with the arc off) faster still.

Programmatic API (for the twin's cell and tests)::

    emu = Dx200Emulator(state_to=("127.0.0.1", port), time_scale=5.0)
    emu.on_arc(lambda ev: ...)          # ArcEvent: arc on/off with time, job, line, condition
    emu.on_segment(lambda ev: ...)      # SegmentEvent: a motion step starts / ends (length, speed, duration)
    emu.on_progress(lambda s: ...)      # ProgressSample: every clock step while a job runs
    emu.start(); emu.ports; emu.snapshot(); emu.job(name); ...; emu.stop()

``emu.ports``: ``ftp_port``, ``command_port`` and, unless HSES is off (``hses_port=None``), ``hses_port``
and ``hses_file_port``.

What happens to a controller outside the command channel (the twin's faults, :mod:`arcloop.twin.faults`):
``raise_alarm(text)``, ``pendant_hold()``, ``emergency_stop()``, ``stop_state_stream()`` and the
``refuse_upload`` hook of the FTP server; they may be called from a callback.

Callbacks run on the emulator's clock thread, in controller-time order (an arc-off of a HOLD or SVON 0
on the command thread): keep them short (:mod:`.events`).
"""
from __future__ import annotations

import logging
import math
import tempfile
import threading
from pathlib import Path
from typing import Callable

import numpy as np

from arcloop.dx200.joint_limits import MachineLimits, load_machine_limits
from arcloop.dx200.state import Dx200State
from arcloop.inform import CheckResult, Job, ValidationConfig
from arcloop.twin.dx200.command_server import CommandServer
from arcloop.twin.dx200.commands import Commands
from arcloop.twin.dx200.controller import ControllerState
from arcloop.twin.dx200.events import ArcEvent, EmulatorSnapshot, Listeners, ProgressSample, SegmentEvent
from arcloop.twin.dx200.ftp import JobFtpServer
from arcloop.twin.dx200.hses_server import HsesServer
from arcloop.twin.dx200.interpreter import JobInterpreter, load_program
from arcloop.twin.dx200.jobs import JobStore, Refusal
from arcloop.twin.dx200.kinematics import CellKinematics, SegmentLength, TcpLinearPath
from arcloop.twin.dx200.motion import MotionPlanner
from arcloop.twin.dx200.state_stream import TICK_S, Instants, StateClock

__all__ = ["ArcEvent", "Dx200Emulator", "EmulatorSnapshot", "ProgressSample", "Refusal", "SegmentEvent",
           "SegmentLength", "TcpLinearPath", "parse_host_port"]

log = logging.getLogger("arcloop.twin.dx200.emulator")


class Dx200Emulator:
    """The emulated controller. ``start()`` binds and serves; ``stop()`` stops every thread and socket.

    Args:
        host: address of the FTP and command servers (127.0.0.1).
        ftp_port, command_port: 0 picks a free port (see :attr:`ports`).
        state_to: (host, port) the UDP state stream goes to, or None for no stream.
        time_scale: controller seconds per wall second.
        jobs_dir: the controller's JOB directory (default: a temporary directory removed at stop).
        segment_length: TCP path length function of a linear step (mm), see :data:`SegmentLength`;
            default: the torch-TCP chord from the core's kinematics (:class:`CellKinematics`).
        validation: how uploaded / started jobs are validated (default: controller bounds, URDF limits).
        limits: machine limits (velocity limits for VJ); default :func:`load_machine_limits`.
        max_packet_rate_hz: wall-clock cap of the UDP stream (packets are decimated above it, to at most
            52 ms of controller time between two: state_stream.MAX_STEP_TICKS).
        interpolation: "tcp": MOVL/SMOVL move the torch TCP on a straight line (:class:`TcpLinearPath`);
            "joint": linear in joint space.
        command_timeout_s: a command connection idle this long is closed.
        payload_timeout_s: a command's payload must arrive within this time.
        urdf_path: the cell URDF of the kinematics (default ``urdf/cell.urdf``).
        hses_port, hses_file_port: the HSES robot-control and file-control UDP ports (0: free ones);
            ``hses_port=None``: no HSES.
        dwell_time_scale: controller seconds per wall second while the controller only counts a TIMER
            down with the arc off (>= time_scale; None: time_scale).
    """

    TICK_S = TICK_S

    def __init__(self, host: str = "127.0.0.1", ftp_port: int = 0, command_port: int = 0,
                 state_to: tuple[str, int] | None = None, time_scale: float = 1.0,
                 jobs_dir: str | Path | None = None, segment_length: SegmentLength | None = None,
                 validation: ValidationConfig | None = None, limits: dict[str, MachineLimits] | None = None,
                 max_packet_rate_hz: float = 2000.0, command_timeout_s: float = 30.0,
                 interpolation: str = "tcp", payload_timeout_s: float = 2.0, ftp_password: str = "",
                 urdf_path: str | Path | None = None, hses_port: int | None = 0,
                 hses_file_port: int = 0, ftp_user: str = "ftp", dwell_time_scale: float | None = None) -> None:
        if not (time_scale > 0 and math.isfinite(time_scale)):
            raise ValueError(f"time_scale: expected a positive number, got {time_scale}")
        if dwell_time_scale is not None and not (dwell_time_scale >= time_scale and math.isfinite(dwell_time_scale)):
            raise ValueError(f"dwell_time_scale: expected a number >= time_scale ({time_scale}), got {dwell_time_scale}")
        if interpolation not in ("joint", "tcp"):
            raise ValueError(f"interpolation: expected joint or tcp, got {interpolation!r}")
        self.host = host
        self._req_ftp_port, self._req_cmd_port = ftp_port, command_port
        self._req_hses_ports: tuple[int, int] | None = None
        self.set_hses_ports(hses_port, hses_file_port)
        self.state_to = state_to
        self.time_scale = float(time_scale)
        self._tmp: tempfile.TemporaryDirectory | None = None
        if jobs_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="arcloop-dx200-")
            jobs_dir = Path(self._tmp.name) / "JOB"
        self.kinematics = CellKinematics.from_urdf(urdf_path)
        self.segment_length: SegmentLength = segment_length or self.kinematics.segment_length
        self.tcp_path = TcpLinearPath(self.kinematics) if interpolation == "tcp" else None
        self.limits = limits or load_machine_limits()
        self.validation = validation or ValidationConfig(limits=self.limits)
        if self.validation.limits is None:
            self.validation.limits = self.limits
        self.command_timeout_s = command_timeout_s
        self.payload_timeout_s = payload_timeout_s
        self.ftp_user, self.ftp_password = ftp_user, ftp_password
        self._store = JobStore(jobs_dir, self.validation)
        self.jobs_dir = self._store.directory
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._listeners = Listeners()
        self._state = ControllerState()
        self._interpreter = JobInterpreter(self._state, self._store,
                                           MotionPlanner(self.limits, self.segment_length, self.tcp_path),
                                           self._listeners)
        self._commands = Commands(self._state, self._interpreter, self._store)
        self._clock = StateClock(self._state, self._interpreter, self._listeners, self._lock, self.time_scale,
                                 max_packet_rate_hz, state_to, dwell_time_scale)
        #: optional ``refuse_upload(file_name) -> why | None``: asked before an FTP upload is stored; a
        #: reason refuses it (``550 JOB REJECTED <why>``), the way a busy or full controller refuses a file
        self.refuse_upload: Callable[[str], str | None] | None = None
        self._ftp: JobFtpServer | None = None
        self._cmd: CommandServer | None = None
        self._hses: HsesServer | None = None
        self._threads: list[threading.Thread] = []
        self.ports: dict[str, int] = {}

    @property
    def sim_time(self) -> float:
        """Controller time (s), read without the lock (a value of one moment; snapshot() for a consistent set)."""
        return self._state.sim_time

    def clock_stats(self) -> dict[str, float]:
        """Wall seconds the clock slept to keep to ``time_scale`` while a job ran and while none ran."""
        return {"paced_running_s": self._clock.paced_running_s, "paced_idle_s": self._clock.paced_idle_s}

    @property
    def motion_arc_time(self) -> float:
        """Controller time (s) with a motion step under way or the arc on (dwell and idle time not counted)."""
        return self._state.motion_arc_s

    @property
    def gate(self) -> Callable[[float], None] | None:
        """Optional ``gate(t)``: called by the clock thread before controller time advances to t; it may
        block (the twin's camera uses it so that no frame is skipped)."""
        return self._clock.gate

    @gate.setter
    def gate(self, fn: Callable[[float], None] | None) -> None:
        self._clock.gate = fn

    @property
    def instants(self) -> Instants | None:
        """Optional instants on the controller's clock (:class:`~.state_stream.Instants`: the twin's camera):
        the clock stops at each one while time advances and calls it there, on the clock thread."""
        return self._clock.instants

    @instants.setter
    def instants(self, it: Instants | None) -> None:
        self._clock.instants = it

    @property
    def idle_clock(self) -> bool:
        """False: controller time stands still while no job runs (the twin: the time a supervisor spends
        between jobs must not depend on how fast the host is)."""
        return self._clock.idle_clock

    @idle_clock.setter
    def idle_clock(self, on: bool) -> None:
        self._clock.idle_clock = bool(on)

    @property
    def max_packet_rate_hz(self) -> float:
        return self._clock.max_packet_rate_hz

    @property
    def packets_sent(self) -> int:
        return self._clock.packets_sent

    def set_hses_ports(self, port: int | None, file_port: int = 0) -> None:
        """Before :meth:`start`: the HSES robot-control and file-control ports (0: free ones; ``port=None``:
        no HSES)."""
        if getattr(self, "_threads", None):
            raise RuntimeError("set_hses_ports: the emulator is already serving")
        if port is None:
            self._req_hses_ports = None
            return
        for what, p in (("hses_port", port), ("hses_file_port", file_port)):
            if isinstance(p, bool) or not isinstance(p, int) or not 0 <= p < 65536:
                raise ValueError(f"{what}: expected a UDP port 0..65535 (0: a free one), got {p!r}")
        self._req_hses_ports = (port, file_port)

    @property
    def hses(self) -> HsesServer | None:
        """The HSES server once started (its variables, cycle mode, request counters), else None."""
        return self._hses

    @property
    def refused_uploads(self) -> int:
        """Uploads the FTP server refused."""
        return self._ftp.refused_uploads if self._ftp is not None else 0

    @property
    def callback_errors(self) -> int:
        """Callbacks that raised."""
        return self._listeners.errors

    # ---- callbacks -----------------------------------------------------------------------------
    def on_arc(self, cb: Callable[[ArcEvent], None]) -> None:
        """Calls ``cb(ArcEvent)`` at every ARCON / ARCOF (and an arc-off when a job stops with the arc on)."""
        self._listeners.arc.append(cb)

    def on_segment(self, cb: Callable[[SegmentEvent], None]) -> None:
        """Calls ``cb(SegmentEvent)`` when a motion (or TIMER) step starts and when it ends."""
        self._listeners.segment.append(cb)

    def on_progress(self, cb: Callable[[ProgressSample], None]) -> None:
        """Calls ``cb(ProgressSample)`` at every clock step (4 ms of controller time, more when the
        stream is decimated) while a step runs."""
        self._listeners.progress.append(cb)

    # ---- life cycle ----------------------------------------------------------------------------
    def start(self) -> dict[str, int]:
        """Binds the servers and starts the threads; returns :attr:`ports`."""
        ftp = self._ftp = JobFtpServer(self._store, self.host, self._req_ftp_port, self.ftp_password,
                                       refuse=lambda name: self.refuse_upload(name) if self.refuse_upload else None,
                                       user=self.ftp_user)
        cmd = self._cmd = CommandServer(self.host, self._req_cmd_port, self.handle_command, self.command_timeout_s,
                                        self.payload_timeout_s)
        self._clock.open()
        self.ports = {"ftp_port": ftp.port, "command_port": cmd.port}
        loops = [(lambda: ftp.serve(self._stop), "dx200-ftp"), (cmd.serve, "dx200-cmd"),
                 (lambda: self._clock.run(self._stop), "dx200-clock")]
        if self._req_hses_ports is not None:
            try:
                hs = self._hses = HsesServer(self.host, *self._req_hses_ports, self._lock, self._state,
                                             self._commands, self._interpreter, self._store,
                                             refuse=lambda name: self.refuse_upload(name) if self.refuse_upload else None)
            except OSError:
                cmd.close()
                ftp.close()
                self._clock.close()
                raise
            self.ports.update(hses_port=hs.port, hses_file_port=hs.file_port)
            loops += [(lambda: hs.serve_robot(self._stop), "dx200-hses"),
                      (lambda: hs.serve_files(self._stop), "dx200-hses-file")]
        for target, name in loops:
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        log.info("DX200 emulator on %s: ftp %d, commands %d, hses %s, state to %s, jobs %s, time x%g", self.host,
                 ftp.port, cmd.port,
                 f"{self.ports['hses_port']}/{self.ports['hses_file_port']}" if self._hses else "off",
                 self.state_to, self.jobs_dir, self.time_scale)
        return self.ports

    def stop(self) -> None:
        """Stops every thread and closes every socket (idempotent)."""
        self._stop.set()
        if self._cmd is not None:
            self._cmd.stopping.set()
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()
        if self._cmd is not None:
            self._cmd.close()
        if self._ftp is not None:
            self._ftp.close()
        if self._hses is not None:
            self._hses.close()
        self._clock.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Dx200Emulator:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- the controller --------------------------------------------------------------------------
    def check_job_text(self, text: str, file_name: str) -> CheckResult:
        """Parse + validate as the controller does at upload and at START."""
        return self._store.check(text, file_name)

    def handle_command(self, cmd: str, payload: str) -> str:
        """Executes one remote command; returns the data reply or raises :class:`Refusal`."""
        with self._lock:
            return self._commands.handle(cmd, payload)

    def snapshot(self) -> EmulatorSnapshot:
        """The controller's state in controller units (rad, s), taken consistently under the lock."""
        with self._lock:
            return self._state.snapshot()

    def job(self, name: str) -> Job:
        """A job in the controller's JOB directory, parsed (as it was uploaded and validated)."""
        return load_program(self._store, name)

    # ---- events outside the command channel (the twin's faults) ------------------------------------
    def raise_alarm(self, text: str) -> None:
        """An alarm (``"<code> <text>"``): ALARM (RALARM answers ``text``), the job stops, the arc goes off,
        the servo goes off; RESET clears it."""
        with self._lock:
            self._interpreter.raise_alarm(text)

    def pendant_hold(self) -> None:
        """HOLD pressed on the pendant: HOLD_PENDANT, motion stops mid-step, the arc goes off, the job stays
        selected (HOLD 0 releases it here: the emulator has no pendant)."""
        with self._lock:
            self._state.hold_pendant = True
            self._interpreter.hold()

    def emergency_stop(self) -> None:
        """The safety circuit opens: the servo goes off, the job stops, the arc goes off (no alarm)."""
        with self._lock:
            self._state.servo_on = False
            self._interpreter.stop("emergency stop", arc_reason="estop")

    def stop_state_stream(self) -> None:
        """The UDP state stream stops for good (the MotoPlus application or its network gone); the
        controller runs on."""
        self._clock.stream_enabled = False

    def set_robot2(self, q: np.ndarray) -> None:
        """Places the second robot (the MA1440 camera robot) at joints q (rad), at once."""
        with self._lock:
            self._state.robot2_q = np.asarray(q, float).copy()

    def state(self) -> Dx200State:
        """The current controller state as a state packet."""
        with self._lock:
            return self._state.packet()


def parse_host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not (0 < int(port) < 65536):
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)
