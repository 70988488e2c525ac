"""A DX200 controller emulator that speaks the real protocols: the twin's robot.

Serves, on ``host`` (127.0.0.1 by default):

- **FTP** (pyftpdlib) with user ``ftp`` and the controller's ``JOB`` directory (mapped onto
  ``jobs_dir``). An uploaded ``.JBI`` is parsed and validated with :mod:`arcloop.inform` as soon as the
  transfer completes; an invalid job is deleted and the upload answered ``550 JOB REJECTED ...`` (with
  the first problems and their lines) instead of ``226``, the way the controller refuses a job it
  cannot load. Only ``.JBI`` files, only inside ``JOB``.
- **Remote commands** (the Ethernet server on "port 80", here ``command_port``):
  ``CONNECT Robot_access Keep-Alive:-1`` -> ``OK: ...``; ``HOSTCTRL_REQUEST <CMD> <len>`` -> ``OK: <CMD>``;
  payload; reply ``0000`` / data, or ``ERROR: <code> <text>``. Commands: SVON, START, HOLD, RESET,
  CANCEL, RSTATS, RPOSJ, DELETE. Malformed input (garbage, truncated or oversized requests, non-ASCII)
  gets ``NG: <why>`` and the connection is closed; a second client gets ``NG: busy`` and is closed.
  Every read has a timeout: nothing can hang the server.
- **UDP state stream** (DESIGN.md §5 layout, :func:`arcloop.dx200_client.encode_state`) to ``state_to``:
  one packet per 4 ms of *controller* time (250 Hz at ``time_scale`` 1). Each packet carries the exact
  state at its sample time (the clock word is controller time in ms), so the stream is deterministic
  whatever the host's scheduling; above ``max_packet_rate_hz`` of wall time, packets are decimated.

Execution: ``MOVJ`` at ``VJ`` % of each joint's velocity limit (the slowest joint sets the time);
``MOVL``/``SMOVL`` at ``V`` mm/s over the TCP path length given by ``segment_length`` (pluggable: by
default the torch-TCP chord from the URDF/KDL kinematics of ``arcloop.core`` when that binding and
``urdf/cell.urdf`` are present, in the table frame for coordinated steps; else a small stand-in MA2010
forward kinematics written from DESIGN.md §4, :func:`tcp_chord_length`); the independent
station's ``+MOVJ`` at its own ``VJ`` (the step ends when both are there); ``SMOVL``'s station follows the
robot's timing. Joints are interpolated linearly in joint space over each step (no acceleration ramps).
``TIMER T=s`` waits, ``ARCON``/``ARCOF`` raise arc events, ``CALL JOB:`` runs a child job, ``END``
returns or ends. The job line (NOP = 0) and step, RUNNING / HOLD / SERVO_ON / ALARM flags follow.
``time_scale`` > 1 runs faster than real time.

Programmatic API (for the twin's plant and renderer, and the lead's sequencer)::

    emu = Dx200Emulator(state_to=("127.0.0.1", port), time_scale=5.0)
    emu.on_arc(lambda ev: ...)          # ArcEvent: arc on/off with time, job, line, condition
    emu.on_segment(lambda ev: ...)      # SegmentEvent: a motion step starts / ends (length, speed, duration)
    emu.on_progress(lambda s: ...)      # ProgressSample: every tick while a job runs (joints, fraction, arc)
    emu.start(); emu.ports; ...; emu.stop()

Callbacks run on the emulator's clock thread, in controller-time order: keep them short (copy out
and return); an exception in one is logged and does not stop the emulator.
"""
from __future__ import annotations

import logging
import math
import shutil
import socket
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from arcloop.dx200 import constants as dx
from arcloop.dx200.client import Dx200State, deg_e4, encode_state
from arcloop.inform import Job, ValidationConfig, check_text
from arcloop.dx200.joint_limits import MachineLimits, load_machine_limits

log = logging.getLogger("arcloop.twin.dx200_emulator")

# ---- a small MA2010 forward kinematics (stand-in for the URDF/KDL kinematics) -----------------------
_MA2010_AXES = np.array([[0, 0, 1], [0, 1, 0], [0, -1, 0], [-1, 0, 0], [0, -1, 0], [-1, 0, 0]], float)
_MA2010_OFFSETS = np.array([[0, 0, 0], [150, 0, 0], [0, 0, 760], [1082, 0, 200], [0, 0, 0], [0, 0, 0]], float)
_MA2010_FLANGE = np.array([100.0, 0, 0])
_R_FLANGE_TORCH = np.array([[-0.927, 0, -0.375], [0, -1, 0], [-0.375, 0, 0.927]])
_P_FLANGE_TORCH = np.array([-44.37, 0.0, 470.0])


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s, C = math.cos(angle), math.sin(angle), 1 - math.cos(angle)
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def ma2010_torch_pose(q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_BT, p_BT_B): torch TCP pose in the MA2010 base frame (mm) from joints (rad), DESIGN.md §4."""
    R = np.eye(3)
    p = np.zeros(3)
    for axis, off, qi in zip(_MA2010_AXES, _MA2010_OFFSETS, np.asarray(q_rad, float)):
        p = p + R @ off
        R = R @ _rot(axis, float(qi))
    p = p + R @ _MA2010_FLANGE
    return R @ _R_FLANGE_TORCH, p + R @ _P_FLANGE_TORCH


def tcp_chord_length(robot_q0: np.ndarray, robot_q1: np.ndarray, station_q0: np.ndarray,
                     station_q1: np.ndarray, coordinated: bool = False) -> float:
    """Stand-in segment length (mm): the straight distance between the torch TCP at both ends (robot
    base frame; the station is ignored, also for coordinated steps)."""
    return float(np.linalg.norm(ma2010_torch_pose(robot_q1)[1] - ma2010_torch_pose(robot_q0)[1]))


#: signature of a segment-length function: (robot_q0, robot_q1, station_q0, station_q1) [rad] -> mm,
#: called with the keyword ``coordinated=True`` for a MOVL of a coordinated RB1,ST1 group (V relative to
#: the part: the length is then measured in the table frame).
SegmentLength = Callable[..., float]


def kinematics_segment_length(urdf_path: str | Path | None = None) -> SegmentLength | None:
    """The URDF/KDL kinematics of ``arcloop.core`` as a segment-length function, or None if the binding
    (``CellModel``, ``forward_kinematics``) or the cell URDF is not available.

    Independent / SMOVL steps: chord of the torch TCP in the world. Coordinated steps: chord of the
    torch TCP expressed in the D500B table frame (p_TableTorch = X_WTable(q_s)^-1 p_WTorch)."""
    try:
        from arcloop import core
        CellModel, fk = core.CellModel, core.forward_kinematics
    except (ImportError, AttributeError):
        return None
    if urdf_path is None:
        from arcloop.util.paths import URDF_DIR
        urdf_path = URDF_DIR / "cell.urdf"
    if not Path(urdf_path).is_file():
        return None
    model = CellModel.from_urdf_file(str(urdf_path))

    def length(rq0, rq1, sq0, sq1, coordinated: bool = False) -> float:
        p = [np.asarray(fk(model, "ma2010", np.asarray(q, float), "tool"))[:3, 3] for q in (rq0, rq1)]
        if coordinated and model.has("d500b"):
            for i, sq in enumerate((sq0, sq1)):
                X = np.asarray(fk(model, "d500b", np.asarray(sq, float), "tool"))
                p[i] = X[:3, :3].T @ (p[i] - X[:3, 3])
        return float(np.linalg.norm(p[1] - p[0]))

    length.source = str(urdf_path)  # type: ignore[attr-defined]
    return length


def _so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix."""
    c = max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-9:
        return 0.5 * w
    if math.pi - th < 1e-6:  # near pi: axis from the symmetric part
        A = (R + np.eye(3)) / 2.0
        axis = A[:, int(np.argmax(np.diag(A)))]
        return th * axis / np.linalg.norm(axis)
    return th * w / (2.0 * math.sin(th))


def _so3_exp(v: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(v))
    return np.eye(3) if th < 1e-12 else _rot(v / th, th)


class TcpLinearPath:
    """Cartesian-linear interpolation of MOVL / SMOVL steps: the torch TCP moves on the straight line
    between the step's end poses (orientation by slerp), joints from the ``arcloop.core`` IK seeded
    with the previous tick's joints. Coordinated steps interpolate the torch pose relative to the table.
    Where IK fails the step falls back to joint interpolation for that tick (counted in ``ik_failures``)."""

    def __init__(self, core, model) -> None:
        self._core, self._model = core, model
        self.ik_failures = 0

    @classmethod
    def from_core(cls, urdf_path: str | Path | None = None) -> TcpLinearPath | None:
        try:
            from arcloop import core
            core.CellModel, core.forward_kinematics, core.inverse_kinematics  # noqa: B018
        except (ImportError, AttributeError):
            return None
        if urdf_path is None:
            from arcloop.util.paths import URDF_DIR
            urdf_path = URDF_DIR / "cell.urdf"
        if not Path(urdf_path).is_file():
            return None
        return cls(core, core.CellModel.from_urdf_file(str(urdf_path)))

    def _X_frame(self, sq: np.ndarray, coordinated: bool) -> np.ndarray:
        if not coordinated:
            return np.eye(4)
        return np.asarray(self._core.forward_kinematics(self._model, "d500b", np.asarray(sq, float), "tool"))

    def prepare(self, rq0, rq1, sq0, sq1, coordinated: bool) -> tuple:
        fk = self._core.forward_kinematics
        ends = []
        for rq, sq in ((rq0, sq0), (rq1, sq1)):
            X_WT = np.asarray(fk(self._model, "ma2010", np.asarray(rq, float), "tool"))
            ends.append(np.linalg.inv(self._X_frame(sq, coordinated)) @ X_WT)
        X0, X1 = ends
        return (coordinated, X0, X1, _so3_log(X0[:3, :3].T @ X1[:3, :3]))

    def at(self, plan: tuple, s: float, sq: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        coordinated, X0, X1, w = plan
        X = np.eye(4)
        X[:3, :3] = X0[:3, :3] @ _so3_exp(s * w)
        X[:3, 3] = X0[:3, 3] + s * (X1[:3, 3] - X0[:3, 3])
        X_W = self._X_frame(sq, coordinated) @ X
        q, info = self._core.inverse_kinematics(self._model, "ma2010", X_W, np.asarray(q_seed, float),
                                                max_retries=0)
        if info.get("status") != "solved":
            self.ik_failures += 1
            return None
        return np.asarray(q, float)


# ---- events -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ArcEvent:
    time_s: float           #: controller time (s)
    on: bool
    job: str
    line: int               #: job line of the ARCON / ARCOF (NOP = 0)
    condition: int | None   #: ASF#/AEF# number


@dataclass(frozen=True)
class SegmentEvent:
    kind: str               #: "start" or "end"
    time_s: float
    job: str
    line: int
    step: int
    op: str                 #: MOVJ, MOVL, SMOVL, TIMER
    duration_s: float
    length_mm: float        #: TCP path length used for the timing (0 for MOVJ / TIMER)
    speed: float | None     #: V (mm/s) or VJ (%)
    robot_q0: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    robot_q1: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    station_q0: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    station_q1: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]


@dataclass(frozen=True)
class ProgressSample:
    time_s: float
    job: str
    line: int
    step: int
    fraction: float         #: 0..1 of the current step
    robot_q: np.ndarray     #: MA2010 joints (rad)
    station_q: np.ndarray   #: D500B joints (rad)
    arc_on: bool


@dataclass(frozen=True)
class EmulatorSnapshot:
    time_s: float               #: controller time (s)
    running: bool
    arc_on: bool
    job: str
    line: int                   #: job line (NOP = 0)
    robot_q: np.ndarray         #: MA2010 joints (rad)
    robot2_q: np.ndarray        #: MA1440 joints (rad)
    station_q: np.ndarray       #: D500B joints (rad)


class _Refusal(Exception):
    def __init__(self, code: int, text: str) -> None:
        super().__init__(f"{code} {text}")
        self.code = code
        self.text = text


# ---- the executor ---------------------------------------------------------------------------------
@dataclass
class _Step:
    job: str
    line: int
    step: int
    op: str
    duration: float
    length_mm: float
    speed: float | None
    rq0: np.ndarray
    rq1: np.ndarray
    sq0: np.ndarray
    sq1: np.ndarray
    elapsed: float = 0.0
    path: tuple | None = None     #: TcpLinearPath plan of a MOVL / SMOVL (None: joint interpolation)


@dataclass
class _Frame:
    job: Job
    pc: int = 0
    steps: list[int] = field(default_factory=list)   # step number per instruction


class Dx200Emulator:
    """The emulated controller. ``start()`` binds and serves; ``stop()`` stops every thread and socket.

    Args:
        host: address of the FTP and command servers (127.0.0.1).
        ftp_port, command_port: 0 picks a free port (see :attr:`ports`).
        state_to: (host, port) the UDP state stream goes to, or None for no stream.
        time_scale: controller seconds per wall second.
        jobs_dir: the controller's JOB directory (default: a temporary directory removed at stop).
        segment_length: TCP path length function of a linear step (mm), see :data:`SegmentLength`;
            default: :func:`kinematics_segment_length` (URDF/KDL) if available, else :func:`tcp_chord_length`.
        validation: how uploaded / started jobs are validated (default: controller bounds, URDF limits).
        limits: machine limits (velocity limits for VJ); default :func:`load_machine_limits`.
        max_packet_rate_hz: wall-clock cap of the UDP stream (packets are decimated above it).
        interpolation: "tcp": MOVL/SMOVL move the torch TCP on a straight line (:class:`TcpLinearPath`,
            needs the ``arcloop.core`` kinematics); "joint": linear in joint space; "auto": tcp if available.
        command_timeout_s: a command connection idle this long is closed; payloads must arrive within it.
    """

    TICK_S = 1.0 / dx.STATE_RATE_HZ
    MAX_LINE = 512
    MAX_PAYLOAD = 1024

    def __init__(self, host: str = "127.0.0.1", ftp_port: int = 0, command_port: int = 0,
                 state_to: tuple[str, int] | None = None, time_scale: float = 1.0,
                 jobs_dir: str | Path | None = None, segment_length: SegmentLength | None = None,
                 validation: ValidationConfig | None = None, limits: dict[str, MachineLimits] | None = None,
                 max_packet_rate_hz: float = 2000.0, command_timeout_s: float = 30.0,
                 interpolation: str = "auto",
                 payload_timeout_s: float = 2.0, ftp_password: str = "") -> None:
        if not (time_scale > 0 and math.isfinite(time_scale)):
            raise ValueError(f"time_scale: expected a positive number, got {time_scale}")
        self.host = host
        self._req_ftp_port, self._req_cmd_port = ftp_port, command_port
        self.state_to = state_to
        self.time_scale = float(time_scale)
        self._tmp = None
        if jobs_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="arcloop-dx200-")
            jobs_dir = Path(self._tmp.name) / "JOB"
        self.jobs_dir = Path(jobs_dir).resolve()
        self.jobs_dir.mkdir(parents=True, exist_ok=True)
        if segment_length is None:
            segment_length = kinematics_segment_length() or tcp_chord_length
        self.segment_length: SegmentLength = segment_length
        if interpolation not in ("auto", "joint", "tcp"):
            raise ValueError(f"interpolation: expected auto, joint or tcp, got {interpolation!r}")
        self.tcp_path = TcpLinearPath.from_core() if interpolation in ("auto", "tcp") else None
        if interpolation == "tcp" and self.tcp_path is None:
            raise ValueError("interpolation='tcp' needs the kinematics of arcloop.core and urdf/cell.urdf")
        self.limits = limits or load_machine_limits()
        self.validation = validation or ValidationConfig(limits=self.limits)
        if self.validation.limits is None:
            self.validation.limits = self.limits
        self.max_packet_rate_hz = max_packet_rate_hz
        self.command_timeout_s = command_timeout_s
        self.payload_timeout_s = payload_timeout_s
        self.ftp_password = ftp_password
        self._arc_cbs: list[Callable[[ArcEvent], None]] = []
        self._seg_cbs: list[Callable[[SegmentEvent], None]] = []
        self._prog_cbs: list[Callable[[ProgressSample], None]] = []
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._sessions: list[threading.Thread] = []
        self._ftp_started = False
        self._cmd_sock: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._ftp_server = None
        self._active_client: socket.socket | None = None
        self.ports: dict[str, int] = {}
        # controller state (under _lock)
        self.sim_time = 0.0
        self.robot_q = np.zeros(6)
        self.station_q = np.zeros(2)
        self.robot2_q = np.zeros(6)
        self.servo_on = False
        self.running = False
        self.hold = False
        self.alarm: str | None = None
        self.error: str | None = None
        self.arc_on = False
        self.job_name = ""
        self.job_line = 0
        self.job_step = 0
        self._stack: list[_Frame] = []
        self._step: _Step | None = None
        #: optional ``gate(t)``: called by the clock thread before controller time advances to t; it may
        #: block (the twin's camera uses it so that no frame is skipped)
        self.gate: Callable[[float], None] | None = None
        #: False: controller time stands still while no job runs (the twin: the time a supervisor
        #: spends between jobs must not depend on how fast the host is)
        self.idle_clock = True
        self.packets_sent = 0
        self.refused_uploads = 0
        self.callback_errors = 0

    # ---- callbacks -----------------------------------------------------------------------------
    def on_arc(self, cb: Callable[[ArcEvent], None]) -> None:
        """Calls ``cb(ArcEvent)`` at every ARCON / ARCOF (and an arc-off when a job stops with the arc on)."""
        self._arc_cbs.append(cb)

    def on_segment(self, cb: Callable[[SegmentEvent], None]) -> None:
        """Calls ``cb(SegmentEvent)`` when a motion (or TIMER) step starts and when it ends."""
        self._seg_cbs.append(cb)

    def on_progress(self, cb: Callable[[ProgressSample], None]) -> None:
        """Calls ``cb(ProgressSample)`` at every tick (4 ms of controller time) while a step runs."""
        self._prog_cbs.append(cb)

    def _emit(self, cbs: list, ev) -> None:
        for cb in cbs:
            try:
                cb(ev)
            except Exception:  # a broken callback must not stop the controller
                self.callback_errors += 1
                if self.callback_errors <= 3:
                    log.exception("emulator callback failed (%d so far; only the first 3 are logged)",
                                  self.callback_errors)

    # ---- life cycle ----------------------------------------------------------------------------
    def start(self) -> dict[str, int]:
        """Binds the servers and starts the threads; returns :attr:`ports`."""
        from arcloop.twin.dx200.ftp import make_ftp_server

        self._ftp_server = make_ftp_server(self, self.host, self._req_ftp_port)
        self._ftp_started = False
        ftp_port = self._ftp_server.socket.getsockname()[1]
        self._cmd_sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._cmd_sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._cmd_sock.bind((self.host, self._req_cmd_port))
        self._cmd_sock.listen(4)
        self._cmd_sock.settimeout(0.2)
        cmd_port = self._cmd_sock.getsockname()[1]
        if self.state_to is not None:
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ports = {"ftp_port": ftp_port, "command_port": cmd_port}
        for target, name in ((self._ftp_loop, "dx200-ftp"), (self._accept_loop, "dx200-cmd"),
                             (self._clock_loop, "dx200-clock")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        log.info("DX200 emulator on %s: ftp %d, commands %d, state to %s, jobs %s, time x%g", self.host,
                 ftp_port, cmd_port, self.state_to, self.jobs_dir, self.time_scale)
        return self.ports

    def stop(self) -> None:
        """Stops every thread and closes every socket (idempotent)."""
        self._stop.set()
        for t in self._threads + self._sessions:
            t.join(timeout=5.0)
        if self._ftp_server is not None and not self._ftp_started:
            self._ftp_server.close_all()     # start() failed before the FTP thread ran
        self._threads.clear()
        self._sessions.clear()
        for s in (self._cmd_sock, self._udp, self._active_client):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self._cmd_sock = self._udp = None
        root = getattr(self._ftp_server, "arcloop_root", None)
        if root:
            shutil.rmtree(root, ignore_errors=True)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Dx200Emulator:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- FTP thread ----------------------------------------------------------------------------
    def _ftp_loop(self) -> None:
        srv = self._ftp_server
        self._ftp_started = True
        try:
            while not self._stop.is_set():
                srv.ioloop.loop(timeout=0.05, blocking=False)
                time.sleep(0.005)
        finally:
            srv.close_all()

    def check_job_text(self, text: str, file_name: str):
        """Parse + validate as the controller does at upload and at START (a CheckResult)."""
        return check_text(text, file_name, self.validation, file_name=file_name)

    # ---- jobs ----------------------------------------------------------------------------------
    def _job_path(self, name: str) -> Path | None:
        want = name.upper() + ".JBI"
        try:
            for p in self.jobs_dir.iterdir():
                if p.name.upper() == want and p.is_file():
                    return p
        except OSError:
            return None
        return None

    def _load_job(self, name: str, depth: int = 0, seen: tuple[str, ...] = ()) -> Job:
        if depth > 8:
            raise _Refusal(2120, f"CALL depth over 8 at {name}")
        path = self._job_path(name)
        if path is None:
            raise _Refusal(2090, f"job {name} not found")
        try:
            text = path.read_bytes().decode("ascii")
        except (OSError, UnicodeDecodeError) as e:
            raise _Refusal(2100, f"job {name} cannot be read: {e}") from None
        res = self.check_job_text(text, path.name)
        if not res.ok or res.job is None:
            raise _Refusal(2100, f"job {name} invalid: {res.messages()[0] if res.messages() else ''}")
        job = res.job
        for inst in job.instructions:
            if inst.op not in ("NOP", "END", "'", "*", "MOVJ", "MOVL", "SMOVL", "ARCON", "ARCOF", "TIMER", "CALL"):
                raise _Refusal(2110, f"job {name} line {inst.index}: {inst.op} is not supported by the emulator")
            if inst.op == "CALL":
                callee = inst.called_job or ""
                if callee.upper() in seen + (name.upper(),):
                    raise _Refusal(2120, f"job {name} calls {callee} recursively")
                self._load_job(callee, depth + 1, seen + (name.upper(),))
        for p in job.positions:
            if p.rectan:
                raise _Refusal(2110, f"job {name}: RECTAN position {p.name} needs IK, not supported by the emulator")
        return job

    def _frame(self, job: Job) -> _Frame:
        steps, n = [], 0
        for inst in job.instructions:
            if inst.motion is not None:
                n += 1
            steps.append(n)
        return _Frame(job, 0, steps)

    def _machine_of(self, job: Job, kind: str) -> str:
        words = {g for grp in job.groups for g in grp}
        if kind == "EC":
            return "D500B"
        return "MA1440" if "RB2" in words and "RB1" not in words else "MA2010"

    def _target(self, job: Job, name: str) -> tuple[str, np.ndarray]:
        p = job.position(name)
        assert p is not None  # validated
        machine = self._machine_of(job, p.kind)
        return ("station" if p.kind == "EC" else "robot"), dx.pulses_to_rad(np.asarray(p.values, float), machine)

    def _joint_time(self, dq: np.ndarray, vj: float | None, machine: str) -> float:
        if vj is None or vj <= 0:
            return 0.0
        vmax = np.asarray(self.limits[machine].velocity_rad_s[: len(dq)], float)
        return float(np.max(np.abs(dq) / (vmax * vj / 100.0))) if len(dq) else 0.0

    def _plan_motion(self, frame: _Frame, inst) -> _Step:
        m = inst.motion
        job = frame.job
        rq0, sq0 = self.robot_q.copy(), self.station_q.copy()
        rq1, sq1 = rq0.copy(), sq0.copy()
        robot_machine = self._machine_of(job, "C")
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
        if m.op == "MOVJ":
            vj = m.speed
            t_robot = self._joint_time(rq1 - rq0, vj, robot_machine)
            st_speed = st_vj if m.plus is not None else vj   # coordinated "MOVJ C EC VJ=": one speed
            t_station = self._joint_time(sq1 - sq0, st_speed, "D500B")
            duration, speed = max(t_robot, t_station), vj
        else:  # MOVL / SMOVL
            v = m.speed or 0.0
            coordinated = any(len(g) > 1 for g in job.groups) and any(t.startswith("EC") for t in m.targets)
            length = float(self.segment_length(rq0, rq1, sq0, sq1, coordinated=coordinated))
            t_robot = length / v if v > 0 else 0.0
            t_station = 0.0
            if m.plus is not None and m.op == "MOVL" and st_vj is not None:
                t_station = self._joint_time(sq1 - sq0, st_vj, "D500B")
            duration, speed = max(t_robot, t_station), v
        step = _Step(job.name, inst.index, frame.steps[frame.pc], m.op, duration, length, speed, rq0, rq1, sq0, sq1)
        if m.op != "MOVJ" and self.tcp_path is not None and length > 1e-6:
            try:
                step.path = self.tcp_path.prepare(rq0, rq1, sq0, sq1, coordinated)
            except Exception:  # kinematics refused the poses: joint interpolation for this step
                log.exception("TCP path of line %d failed; joint interpolation", inst.index)
        return step

    # ---- commands (called under the lock) --------------------------------------------------------
    def _cmd_start(self, name: str) -> None:
        if self.alarm:
            raise _Refusal(4010, f"alarm {self.alarm}: RESET first")
        if self.error:
            raise _Refusal(4020, f"error {self.error}: CANCEL first")
        if not self.servo_on:
            raise _Refusal(2070, "servo is off")
        if self.hold:
            raise _Refusal(2080, "hold is on")
        if self.running:
            raise _Refusal(2060, "a job is running")
        if not name:
            if not self._stack:
                raise _Refusal(2090, "no job selected")
            self.running = True   # resume
            return
        job = self._load_job(name)
        self._stack = [self._frame(job)]
        self._step = None
        self.job_name, self.job_line, self.job_step = job.name, 0, 0
        self.running = True

    def _stop_job(self, reason: str | None) -> None:
        if self.arc_on:
            self.arc_on = False
            self._emit(self._arc_cbs, ArcEvent(self.sim_time, False, self.job_name, self.job_line, None))
        self.running = False
        self._stack = []
        self._step = None
        if reason:
            log.warning("job stopped: %s", reason)

    def handle_command(self, cmd: str, payload: str) -> str:
        """Executes one remote command; returns the data reply or raises _Refusal."""
        with self._lock:
            arg = payload.strip("\r\n ").strip()
            if cmd == "SVON":
                if arg not in ("0", "1"):
                    raise _Refusal(3010, f"SVON expects 1 or 0, got {arg!r}")
                if arg == "1":
                    if self.alarm:
                        raise _Refusal(4010, f"alarm {self.alarm}: RESET first")
                    self.servo_on = True
                else:
                    self.servo_on = False
                    if self.running or self._stack:
                        self._stop_job("servo off")
                return "0000"
            if cmd == "START":
                self._cmd_start(arg[:-4] if arg.upper().endswith(".JBI") else arg)
                return "0000"
            if cmd == "HOLD":
                if arg not in ("0", "1"):
                    raise _Refusal(3010, f"HOLD expects 1 or 0, got {arg!r}")
                self.hold = arg == "1"
                if self.hold:
                    self.running = False   # the job stays selected; START with no name resumes
                return "0000"
            if cmd == "RESET":
                self.alarm = None
                return "0000"
            if cmd == "CANCEL":
                self.error = None
                return "0000"
            if cmd == "RSTATS":
                bits1 = {"STEP": False, "1_CYCLE": False, "AUTO": True, "RUNNING": self.running,
                         "SAFETY_SPEED": False, "TEACH": False, "PLAY": True, "COMMAND_REMOTE": True}
                word1 = sum(1 << b for b, n in enumerate(dx.RSTATS1_BITS) if bits1[n])
                bits2 = {"HOLD_PENDANT": False, "HOLD_EXTERNAL": False, "HOLD_COMMAND": self.hold,
                         "ALARM": self.alarm is not None, "ERROR": self.error is not None, "SERVO_ON": self.servo_on}
                word2 = sum(1 << b for b, n in dx.RSTATS2_BITS.items() if bits2[n])
                return f"{word1},{word2}"
            if cmd == "RPOSJ":
                rp = dx.rad_to_pulses(self.robot_q, "MA2010")
                sp = dx.rad_to_pulses(self.station_q, "D500B")
                return ",".join(str(int(x)) for x in (*rp, *sp))
            if cmd == "DELETE":
                if not arg:
                    raise _Refusal(3010, "DELETE expects a job name")
                if self._stack and any(f.job.name.upper() == arg.upper() for f in self._stack):
                    raise _Refusal(2130, f"job {arg} is in use")
                p = self._job_path(arg)
                if p is None:
                    raise _Refusal(2090, f"job {arg} not found")
                p.unlink()
                return "0000"
        raise _Refusal(3000, f"unknown command {cmd}")

    # ---- the clock: executor + UDP stream ------------------------------------------------------
    def _advance(self, dt: float) -> None:
        """Advances controller time by ``dt`` (s), executing instructions exactly in order."""
        t_end = self.sim_time + dt
        guard = 0
        while self.running and not self.hold and self._stack:
            guard += 1
            if guard > 100000:
                self._stop_job("instruction loop without progress")
                self.error = "loop"
                break
            st = self._step
            if st is not None:
                remaining = st.duration - st.elapsed
                avail = t_end - self.sim_time
                if remaining > avail:
                    st.elapsed += avail
                    self.sim_time = t_end
                    f = st.elapsed / st.duration if st.duration > 0 else 1.0
                    self.station_q = st.sq0 + (st.sq1 - st.sq0) * f
                    q = None
                    if st.path is not None:
                        q = self.tcp_path.at(st.path, f, self.station_q, self.robot_q)  # type: ignore[union-attr]
                    self.robot_q = q if q is not None else st.rq0 + (st.rq1 - st.rq0) * f
                    return
                self.sim_time += max(remaining, 0.0)
                self.robot_q, self.station_q = st.rq1.copy(), st.sq1.copy()
                self._step = None
                self._stack[-1].pc += 1
                self._emit(self._seg_cbs, self._seg_event("end", st))
                continue
            frame = self._stack[-1]
            if frame.pc >= len(frame.job.instructions):
                self._stack.pop()
                if not self._stack:
                    self._stop_job(None)
                continue
            inst = frame.job.instructions[frame.pc]
            self.job_name, self.job_line, self.job_step = frame.job.name, inst.index, frame.steps[frame.pc]
            op = inst.op
            if inst.motion is not None:
                self._step = self._plan_motion(frame, inst)
                self._emit(self._seg_cbs, self._seg_event("start", self._step))
                continue
            if op == "TIMER":
                secs = 0.0
                for w in inst.args():
                    if w.upper().startswith("T="):
                        try:
                            secs = float(w[2:])
                        except ValueError:
                            secs = 0.0
                q_r, q_s = self.robot_q.copy(), self.station_q.copy()
                self._step = _Step(frame.job.name, inst.index, frame.steps[frame.pc], "TIMER", max(secs, 0.0), 0.0,
                                   None, q_r, q_r.copy(), q_s, q_s.copy())
                self._emit(self._seg_cbs, self._seg_event("start", self._step))
                continue
            if op in ("ARCON", "ARCOF"):
                self.arc_on = op == "ARCON"
                self._emit(self._arc_cbs, ArcEvent(self.sim_time, self.arc_on, frame.job.name, inst.index,
                                                   inst.condition))
            elif op == "CALL":
                try:
                    child = self._load_job(inst.called_job or "")
                except _Refusal as e:
                    self._stop_job(str(e))
                    self.alarm = f"{e.code} {e.text}"
                    break
                frame.pc += 1
                self._stack.append(self._frame(child))
                continue
            elif op == "END":
                self._stack.pop()
                if not self._stack:
                    self._stop_job(None)
                continue
            frame.pc += 1
        self.sim_time = t_end

    def _seg_event(self, kind: str, st: _Step) -> SegmentEvent:
        return SegmentEvent(kind, self.sim_time, st.job, st.line, st.step, st.op, st.duration, st.length_mm, st.speed,
                            st.rq0, st.rq1, st.sq0, st.sq1)

    def snapshot(self) -> "EmulatorSnapshot":
        """The controller's state in controller units (rad, s), taken consistently under the lock."""
        with self._lock:
            return EmulatorSnapshot(self.sim_time, self.running, self.arc_on, self.job_name, self.job_line,
                                    self.robot_q.copy(), self.robot2_q.copy(), self.station_q.copy())

    def job(self, name: str) -> Job:
        """A job in the controller's JOB directory, parsed (as it was uploaded and validated)."""
        return self._load_job(name)

    def set_robot2(self, q: np.ndarray) -> None:
        """Places the second robot (the MA1440 camera robot) at joints q (rad), at once."""
        with self._lock:
            self.robot2_q = np.asarray(q, float).copy()

    def state(self) -> Dx200State:
        """The current controller state as a state packet."""
        with self._lock:
            flags = dx.FLAG_AUTO | dx.FLAG_PLAY | dx.FLAG_COMMAND_REMOTE
            if self.running:
                flags |= dx.FLAG_RUNNING
            if self.hold:
                flags |= dx.FLAG_HOLD
            if self.servo_on:
                flags |= dx.FLAG_SERVO_ON
            if self.alarm:
                flags |= dx.FLAG_ALARM
            if self.error:
                flags |= dx.FLAG_ERROR
            return Dx200State(
                clock=int(round(self.sim_time * 1000.0)) & 0x7FFFFFFF,
                robot1_pulses=dx.rad_to_pulses(self.robot_q, "MA2010").astype(np.int32),
                robot2_pulses=dx.rad_to_pulses(self.robot2_q, "MA1440").astype(np.int32),
                station_pulses=dx.rad_to_pulses(self.station_q, "D500B").astype(np.int32),
                flags=flags, job_line=self.job_line, job_step=self.job_step,
                robot1_deg_e4=deg_e4(self.robot_q), robot2_deg_e4=deg_e4(self.robot2_q),
                station_deg_e4=deg_e4(self.station_q))

    def _clock_loop(self) -> None:
        ticks_per_packet = max(1, math.ceil(dx.STATE_RATE_HZ * self.time_scale / self.max_packet_rate_hz))
        dt = self.TICK_S * ticks_per_packet           # controller time per iteration
        wall_dt = dt / self.time_scale
        next_wall = time.monotonic()
        while not self._stop.is_set():
            next_wall += wall_dt
            delay = next_wall - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:        # far behind (host stalled): do not burst, resume from now
                next_wall = time.monotonic()
            gate = self.gate
            if gate is not None:
                # A slower component (the twin's camera) holds the clock until it has caught up:
                # the twin runs as fast as its slowest part, never faster than time_scale.
                gate(self.sim_time + dt)
                if time.monotonic() > next_wall + 0.5:
                    next_wall = time.monotonic()
            with self._lock:
                try:
                    if self.running or self.idle_clock:
                        self._advance(dt)
                except Exception:
                    log.exception("executor failed; job stopped")
                    self._stop_job("internal error")
                    self.error = "internal"
                st = self._step
                if st is not None and self.running and self._prog_cbs:
                    f = st.elapsed / st.duration if st.duration > 0 else 1.0
                    sample = ProgressSample(self.sim_time, st.job, st.line, st.step, f, self.robot_q.copy(),
                                            self.station_q.copy(), self.arc_on)
                else:
                    sample = None
                packet = encode_state(self.state()) if self._udp is not None else None
            if sample is not None:
                self._emit(self._prog_cbs, sample)
            if packet is not None and self.state_to is not None:
                try:
                    self._udp.sendto(packet, self.state_to)  # type: ignore[union-attr]
                    self.packets_sent += 1
                except OSError:
                    pass

    # ---- the command server --------------------------------------------------------------------
    def _accept_loop(self) -> None:
        assert self._cmd_sock is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._cmd_sock.accept()
            except socket.timeout:
                continue
            except OSError:
                break
            # a client that just left may still be closing: give it a moment before refusing
            deadline = time.monotonic() + 0.3
            while True:
                with self._lock:
                    busy = self._active_client is not None
                    if not busy:
                        self._active_client = conn
                if not busy or time.monotonic() > deadline:
                    break
                time.sleep(0.01)
            if busy:
                try:
                    conn.settimeout(1.0)
                    conn.sendall(b"NG: busy: another client is connected\r\n")
                except OSError:
                    pass
                conn.close()
                continue
            t = threading.Thread(target=self._serve_client, args=(conn,), name="dx200-client", daemon=True)
            t.start()
            self._sessions = [x for x in self._sessions if x.is_alive()] + [t]

    def _serve_client(self, conn: socket.socket) -> None:
        try:
            _CommandSession(self, conn).run()
        except Exception:
            log.exception("command session failed")
        finally:
            with self._lock:
                if self._active_client is conn:
                    self._active_client = None
            try:
                conn.close()
            except OSError:
                pass


class _Closed(Exception):
    pass


class _CommandSession:
    """One client of the remote command server."""

    def __init__(self, emu: Dx200Emulator, conn: socket.socket) -> None:
        self.emu, self.conn, self.buf = emu, conn, b""

    def send(self, text: str) -> None:
        try:
            self.conn.sendall(text.encode("ascii", "replace"))
        except OSError:
            raise _Closed() from None

    def ng(self, why: str) -> None:
        self.send(f"NG: {why}\r\n")
        raise _Closed()

    def _recv(self, deadline: float) -> None:
        while not self.emu._stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError()
            self.conn.settimeout(min(remaining, 0.2))
            try:
                chunk = self.conn.recv(4096)
            except socket.timeout:
                continue
            except OSError:
                raise _Closed() from None
            if not chunk:
                raise _Closed()
            self.buf += chunk
            return
        raise _Closed()

    def read_line(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while b"\n" not in self.buf:
            if len(self.buf) > self.emu.MAX_LINE:
                self.ng(f"request line longer than {self.emu.MAX_LINE} bytes")
            try:
                self._recv(deadline)
            except TimeoutError:
                if self.buf:
                    self.ng("truncated request (no end of line)")
                raise _Closed() from None
        line, _, rest = self.buf.partition(b"\n")
        self.buf = rest
        if len(line) > self.emu.MAX_LINE:
            self.ng(f"request line longer than {self.emu.MAX_LINE} bytes")
        try:
            return line.decode("ascii").rstrip("\r")
        except UnicodeDecodeError:
            self.ng("request is not ASCII")
        return ""

    def read_payload(self, n: int) -> str:
        deadline = time.monotonic() + self.emu.payload_timeout_s
        while len(self.buf) < n:
            try:
                self._recv(deadline)
            except TimeoutError:
                self.ng(f"truncated payload: {len(self.buf)} of {n} bytes")
        data, self.buf = self.buf[:n], self.buf[n:]
        try:
            return data.decode("ascii")
        except UnicodeDecodeError:
            self.ng("payload is not ASCII")
        return ""

    def run(self) -> None:
        try:
            first = self.read_line(self.emu.command_timeout_s)
            words = first.split()
            if len(words) < 2 or words[0] != "CONNECT" or words[1] != "Robot_access":
                self.ng("expected 'CONNECT Robot_access [Keep-Alive:-1]'")
            keep = any(w.startswith("Keep-Alive:") for w in words[2:])
            self.send("OK: DX Information Server( Ver. arcloop-twin-1.0 )\r\n")
            while True:
                line = self.read_line(self.emu.command_timeout_s)
                words = line.split()
                if len(words) != 3 or words[0] != "HOSTCTRL_REQUEST":
                    self.ng("expected 'HOSTCTRL_REQUEST <command> <payload length>'")
                cmd, length = words[1], words[2]
                if not length.isdigit():
                    self.ng(f"payload length must be a non-negative integer, got {length!r}")
                n = int(length)
                if n > self.emu.MAX_PAYLOAD:
                    self.ng(f"payload of {n} bytes is larger than {self.emu.MAX_PAYLOAD}")
                if cmd not in dx.COMMANDS:
                    if n:
                        self.send(f"OK: {cmd}\r\n")
                        self.read_payload(n)
                        self.send(f"ERROR: 3000 unknown command {cmd}\r")
                    else:
                        self.send(f"NG: unknown command {cmd}\r\n")
                    continue
                self.send(f"OK: {cmd}\r\n")
                payload = self.read_payload(n) if n else ""
                try:
                    reply = self.emu.handle_command(cmd, payload)
                    self.send(reply + "\r")
                except _Refusal as e:
                    self.send(f"ERROR: {e.code} {e.text}\r")
                if not keep:
                    raise _Closed()
        except _Closed:
            return


def parse_host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not (0 < int(port) < 65536):
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)
