"""The emulated controller's clock and its UDP state stream (docs/dx200.md packet, :mod:`arcloop.dx200.state`).

Controller time advances in ticks of 4 ms (250 Hz at ``time_scale`` 1), paced against the wall clock;
each tick the job interpreter runs and one packet goes to ``state_to`` carrying the exact state at its
sample time (its clock word is controller time in ms), so the stream is deterministic whatever the
host's scheduling. Above ``max_packet_rate_hz`` of wall time several ticks go into one step and only its
last state is sent (the stream is decimated), up to :data:`MAX_STEP_TICKS` (52 ms, under the daemon's 0.1 s
joint gap): above time scale ~160 the packets then come faster than ``max_packet_rate_hz``. Progress samples go to the listeners once per step. While
the controller only counts a TIMER down with the arc off (a dwell), the clock may run at
``dwell_time_scale`` instead (the twin's interpass waits: controller time, packets and frames as ever, in
less wall time).

The twin's camera takes its frames on this clock (:class:`Instants`): a step that spans a frame's
instant first advances the controller to exactly that instant, lets the camera take its frame there
(on this thread, the controller standing still meanwhile), then goes on to the step's end; once the
step's packet is sent the camera publishes what it took (a frame reaches the daemon after the joint
states of its time, as on a cell, so no frame waits there for the stream). So every frame shows the
cell at its own timestamp, none is skipped, and the camera costs no thread hand-off per frame (two
threads passing a condition back and forth were 7 % of the twin's time, issue 15).
Packets are encoded by :class:`~.state_packet.PacketEncoder` and sent on a connected socket.
"""
from __future__ import annotations

import logging
import math
import socket
import threading
import time
from typing import Callable, Protocol

from arcloop.dx200 import constants as dx
from arcloop.twin.dx200.controller import ControllerState
from arcloop.twin.dx200.events import Listeners, ProgressSample
from arcloop.twin.dx200.interpreter import JobInterpreter
from arcloop.twin.dx200.state_packet import PacketEncoder

log = logging.getLogger("arcloop.twin.dx200.state_stream")

TICK_S = 1.0 / dx.STATE_RATE_HZ
#: a motion step's ticks at most (52 ms of controller time): the daemon interpolates the joints between two
#: packets at most 0.1 s apart (its max_gap), so the decimation stops there and the wall rate grows instead
MAX_STEP_TICKS = 13
#: wall seconds after a START by name that a dwell keeps the usual pace unless a status read has seen the job
#: running (ControllerState.run_seen): a job polled by nobody still gets its faster dwell
DWELL_UNSEEN_WALL_S = 0.05


class Instants(Protocol):
    """What takes something at given controller instants on the clock (the twin's camera)."""

    def next_instant(self) -> float:
        """Controller time (s) of the next instant wanted."""
        ...

    def at_instant(self, t: float, after_job: bool = False) -> None:
        """The controller stands at exactly ``t`` (the instant :meth:`next_instant` gave): take it, and move
        the next instant on. ``after_job``: the first instant after a job stopped (a camera streams on:
        its next frame is what tells the daemon that the job's frames are all in). Called on the clock
        thread without the emulator's lock; it may block (the controller waits)."""
        ...

    def after_step(self) -> None:
        """The step's state packet has gone out: what was taken at its instants may go out too (a camera's
        frame reaches the daemon after the joint states of its time, as on a cell). May block."""
        ...

    def after_job_horizon_s(self) -> float:
        """How far past a job's stop (controller s) the instant after it may lie and still be taken: a
        camera's frame period at its full rate, plus 1 ms. A camera slowed between
        layers has its next frame further away: none is taken then (no layer is armed, nothing waits for
        it), so the controller never moves on by a slow camera's period after a job."""
        ...


class StateClock:
    """Advances ``interpreter`` (on ``state``, under ``lock``) ``time_scale`` controller seconds per wall
    second and streams the state to ``state_to`` (None: no stream)."""

    def __init__(self, state: ControllerState, interpreter: JobInterpreter, listeners: Listeners,
                 lock: threading.RLock, time_scale: float, max_packet_rate_hz: float,
                 state_to: tuple[str, int] | None, dwell_time_scale: float | None = None) -> None:
        self.s = state
        self.interpreter = interpreter
        self.listeners = listeners
        self._lock = lock
        self.time_scale = time_scale
        self.state_to = state_to
        self.max_packet_rate_hz = max_packet_rate_hz
        ticks_per_step = max(1, min(math.ceil(dx.STATE_RATE_HZ * time_scale / max_packet_rate_hz), MAX_STEP_TICKS))
        self.dt = TICK_S * ticks_per_step    # controller time per step
        #: controller seconds per wall second while the controller only counts a TIMER down with the arc
        #: off (a dwell: nothing moves, nothing welds; the twin: an interpass wait need not cost its wall
        #: time); the steps are longer by as much, so the packets keep to max_packet_rate_hz
        self.dwell_time_scale = float(dwell_time_scale or time_scale)   # >= time_scale (the emulator checks)
        self._dwell_ticks = max(1, math.ceil(dx.STATE_RATE_HZ * self.dwell_time_scale / max_packet_rate_hz))
        #: optional ``gate(t)``: called before controller time advances to t; it may block (a listener may
        #: hold the clock until it has caught up: the emulator then runs as fast as its slowest part,
        #: never faster than time_scale)
        self.gate: Callable[[float], None] | None = None
        #: optional instants on the clock (the twin's camera, :class:`Instants`): the controller stops at
        #: each one that falls within a step while time advances
        self.instants: Instants | None = None
        self._encoder = PacketEncoder()
        self._stop_event: threading.Event | None = None
        self._after_job = False        # a job stopped in the last step: take the instant after it
        #: wall seconds the clock slept to keep to time_scale, while a job ran / while none ran
        self.paced_running_s = 0.0
        self.paced_idle_s = 0.0
        #: False: controller time stands still while no job runs
        self.idle_clock = True
        self.packets_sent = 0
        #: False: no more packets (the twin's state-loss fault); the clock runs on
        self.stream_enabled = True
        self._udp: socket.socket | None = None

    def open(self) -> None:
        if self.state_to is not None and self._udp is None:
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            # connected: send() skips the address lookup of sendto() per packet; a closed port's ICMP
            # error comes back as ConnectionRefusedError (an OSError) on a later send, ignored like before
            self._udp.connect(self.state_to)

    def close(self) -> None:
        if self._udp is not None:
            self._udp.close()
            self._udp = None

    def _advance(self, dt: float) -> None:
        """Advances the controller by ``dt`` (under the lock)."""
        try:
            self.interpreter.advance(dt)
        except Exception:
            log.exception("executor failed; job stopped")
            self.interpreter.stop("internal error")
            self.s.error = "internal"

    def _to_instants(self, t_end: float) -> None:
        """Advances the controller through every instant wanted up to ``t_end`` (a step that advances),
        taking each one there; a job that stops within the step leaves the step's time running on (as
        the interpreter does), so the instants after the stop are taken with no job running."""
        inst = self.instants
        while inst is not None and not self._stopping:
            t = inst.next_instant()
            if t > t_end:
                return
            with self._lock:
                if t > self.s.sim_time:
                    self._advance(t - self.s.sim_time)
                running = self.s.running
                sample = self.interpreter.progress() if self.listeners.progress else None
            if sample is not None:   # the listeners see the state at the instant too
                self.listeners.progress_sample(sample)
            inst.at_instant(t, after_job=not running)
            inst = self.instants

    def _after_job_instant(self) -> None:
        """A job stopped in the last step and time stands still (``idle_clock`` False): the controller goes
        on through the next instants, up to the first one at least 1 ms after the packet that showed the
        stop (its clock word is in ms), and takes them there. Without it the twin's camera would go dark
        with the controller and the daemon would wait its quiet grace time (0.25 s of wall time) for the
        layer's last frames each layer; a real camera's next frame ends that wait. The controller moves on
        by about one frame period of its time, the same whatever the host's speed, and not at all past the
        camera's :meth:`Instants.after_job_horizon_s`."""
        inst = self.instants
        if inst is None or self._stopping:
            return
        with self._lock:
            if self.s.running:
                return             # started again meanwhile: the instants come with the job's time
            last = self.s.sim_time   # the time of the packet that showed the stop
        horizon = inst.after_job_horizon_s()
        while inst is not None and not self._stopping:
            t = inst.next_instant()
            if t > last + horizon:
                return             # a camera slowed between layers: no layer armed, nobody waits for it
            with self._lock:
                if self.s.running:
                    return
                if t > self.s.sim_time:
                    self._advance(t - self.s.sim_time)    # no job runs: only the clock moves
            inst.at_instant(t, after_job=True)
            if t > last + 1e-3:
                return
            inst = self.instants

    def _step_length(self) -> tuple[float, float]:
        """(controller time of the next step, its time scale): a dwell's steps are longer and faster, up to
        the dwell's end on the 4 ms tick grid, so the first step after it has the usual length."""
        if self.dwell_time_scale <= self.time_scale:
            return self.dt, self.time_scale
        with self._lock:
            left = self.interpreter.dwell_remaining()
            if left is None or left < 2 * self.dt:   # no dwell under way (most steps): nothing more to read
                return self.dt, self.time_scale
            seen = self.s.run_seen or time.monotonic() - self.s.started_wall_s >= DWELL_UNSEEN_WALL_S
        if not seen:
            return self.dt, self.time_scale
        ticks = min(self._dwell_ticks, int(left / TICK_S))
        return TICK_S * ticks, self.dwell_time_scale

    def _step(self, dt: float) -> tuple[ProgressSample | None, bytes | None]:
        """One step of ``dt`` under the lock: (progress sample, packet)."""
        with self._lock:
            t_end = self.s.sim_time + dt
            advancing = self.s.running or self.idle_clock
        if advancing and self.instants is not None:
            self._to_instants(t_end)
        elif self._after_job:
            self._after_job = False
            self._after_job_instant()
        with self._lock:
            if advancing and t_end > self.s.sim_time:
                self._advance(t_end - self.s.sim_time)
            # a job that ran in this step and stopped: the next step takes the instant after it
            self._after_job = advancing and not self.s.running and not self.idle_clock
            sample = self.interpreter.progress() if self.listeners.progress else None
            packet = self.s.packet_bytes(self._encoder) if self._udp is not None else None
        return sample, packet

    def run(self, stop: threading.Event) -> None:
        """The clock loop (run it on its own thread) until ``stop`` is set."""
        next_wall = time.monotonic()
        self._stop_event = stop
        while not stop.is_set():
            dt, scale = self._step_length()
            next_wall += dt / scale
            delay = next_wall - time.monotonic()
            if delay > 0:
                t_sleep = time.monotonic()
                time.sleep(delay)
                # where the wall time goes (twin/status "clock"): pacing while a job runs means the
                # clock was ahead of time_scale; between jobs it is the supervisor's turn
                slept = time.monotonic() - t_sleep
                if self.s.running:
                    self.paced_running_s += slept
                else:
                    self.paced_idle_s += slept
            elif delay < -0.5:        # far behind (host stalled): do not burst, resume from now
                next_wall = time.monotonic()
            gate = self.gate
            if gate is not None:
                gate(self.s.sim_time + dt)
            sample, packet = self._step(dt)
            if time.monotonic() > next_wall + 0.5:   # a gate or an instant held the clock: resume from now
                next_wall = time.monotonic()
            if sample is not None:
                self.listeners.progress_sample(sample)
            udp = self._udp
            if packet is not None and udp is not None and self.stream_enabled:
                try:
                    udp.send(packet)
                    self.packets_sent += 1
                except OSError:
                    pass
            inst = self.instants
            if inst is not None:
                inst.after_step()

    @property
    def _stopping(self) -> bool:
        ev = self._stop_event
        return ev is not None and ev.is_set()
