"""The twin's GigE Vision camera: starts ``arcloop-gv-camera``, feeds it the rendered frames, stops it.

``arcloop-gv-camera`` (C++, ``cpp/src/twin_camera/``) is an Aravis fake GigE Vision camera on
127.0.0.1:3956 whose frames are the twin's: each camera-frame message written to its stdin (the layout
of the Zenoh frames, :mod:`arcloop.bus.frames`) goes out once as a GigE Vision frame stamped with the
frame's own time (the emulator's controller clock, ns). A GigE Vision client (the daemon's GenICam
source) opens it by IP address, ``127.0.0.1`` -- never by device id: Aravis finds a device id by
broadcast discovery on every interface, and the camera does not answer broadcasts.

:class:`GvCameraFeed` owns the process: :meth:`start` runs it (``$ARCLOOP_GV_CAMERA`` or the build
tree's ``build/arcloop-gv-camera``) and waits for its ready line; :meth:`send` queues one frame message,
waiting a bounded time for room (a writer thread feeds the pipe; a queue still full drops the frame and
counts it); :meth:`stop` closes the pipe, so the program streams what it has, reports
its counters and exits; :meth:`status` says what was sent, what was not and what the camera reports.

The program's stdout is one JSON object per line (``ready``, ``event: stream``, ``event: stats``,
``stopped``: cpp/src/twin_camera/gv_camera_main.cpp); its stderr goes where the twin's goes.
"""
from __future__ import annotations

import json
import logging
import os
import queue
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from arcloop.util.paths import find_program

log = logging.getLogger("arcloop.twin.gv_feed")

#: GigE Vision's control port: fixed by the standard and by Aravis (one camera per address)
GVCP_PORT = 3956


class GvCameraError(RuntimeError):
    """The twin's GigE Vision camera did not start, or its program misbehaved."""


def gvcp_lock_path(address: str) -> Path:
    """The machine-wide lock file of one loopback address's GVCP port (the tests' and benches' too)."""
    return Path("/tmp") / f"arcloop-gvcp-{address}.lock"


class GvcpLock:
    """Holds ``address``:3956 for one twin at a time: two twin GigE Vision cameras cannot share the port
    (GigE Vision fixes it), so a second twin build with a genicam camera waits for the first, up to
    ``timeout_s``, then fails with what to do. A flock: released when the holder exits, even killed."""

    def __init__(self, address: str = "127.0.0.1", timeout_s: float = 120.0) -> None:
        self.path = gvcp_lock_path(address)
        self.address, self.timeout_s = address, timeout_s
        self._fd: int | None = None

    def acquire(self) -> "GvcpLock":
        import fcntl

        fd = os.open(self.path, os.O_CREAT | os.O_RDWR | os.O_CLOEXEC, 0o666)
        deadline = time.monotonic() + self.timeout_s
        waited = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    os.close(fd)
                    raise GvCameraError(f"another twin's GigE Vision camera holds {self.address}:{GVCP_PORT} "
                                        f"(lock {self.path}) for more than {self.timeout_s:.0f} s: let that "
                                        f"build finish, or run this one with a twin camera over Zenoh "
                                        f"(camera.source.kind twin)")
                if not waited:
                    log.warning("waiting for another twin's GigE Vision camera on %s:%d (lock %s)",
                                self.address, GVCP_PORT, self.path)
                    waited = True
                time.sleep(0.2)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)   # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> "GvcpLock":
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


def gv_camera_executable() -> Path:
    """arcloop-gv-camera: $ARCLOOP_GV_CAMERA, else the venv's bin/, else the build tree's, else PATH."""
    return find_program("arcloop-gv-camera", "ARCLOOP_GV_CAMERA", "build it (`cmake --build build`)")


class GvCameraFeed:
    """One twin GigE Vision camera process and the pipe that feeds it.

    ``width`` x ``height``: the sensor (px), the size of every frame sent; ``fps``: the frame rate the
    camera reports (Hz; frames go out when they are sent); ``serial``: its serial number = DeviceID;
    ``address``: the loopback address it answers on; ``packet_size``: its initial GevSCPSPacketSize
    (bytes); ``link_mbps``: the link its packets are paced to (Mbit/s, 0: unpaced); ``queue_frames``:
    frames waiting for the pipe before :meth:`send` drops; ``executable``: the program (None:
    :func:`gv_camera_executable`); ``stderr``: where the program's stderr goes (None: this process's)."""

    def __init__(self, width: int = 320, height: int = 240, *, fps: float = 30.0, serial: str = "TWIN01",
                 address: str = "127.0.0.1", packet_size: int = 1400, link_mbps: float = 1000.0,
                 queue_frames: int = 64, executable: str | Path | None = None, stderr: Any = None) -> None:
        if queue_frames < 1:
            raise ValueError(f"gv_feed: queue_frames must be >= 1, got {queue_frames}")
        self.width, self.height = int(width), int(height)
        self.args = ["--address", address, "--serial", serial, "--width", str(self.width), "--height",
                     str(self.height), "--fps", repr(float(fps)), "--packet-size", str(int(packet_size)),
                     "--link-mbps", repr(float(link_mbps))]
        self.executable = Path(executable) if executable is not None else None
        self._stderr = stderr
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=queue_frames)
        self._proc: subprocess.Popen | None = None
        self._writer: threading.Thread | None = None
        self._reader: threading.Thread | None = None
        self._lock = threading.Lock()
        self._ready: dict[str, Any] | None = None
        self._ready_event = threading.Event()
        self._stopped_event = threading.Event()
        self._stream: dict[str, Any] = {}
        self._camera: dict[str, Any] = {}          # the program's last counters
        self._final: dict[str, Any] | None = None  # its "stopped" line
        self._closing = False
        self.frames_queued = 0
        self.frames_written = 0
        #: frames not sent, by reason: the queue was full, the feed was stopped, the pipe broke
        self.not_sent = {"queue_full": 0, "stopped": 0, "pipe_error": 0}

    # ---- lifecycle --------------------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """Starts the program; returns its ready line (``address``, ``device_id``, ``gvcp_port``, ...).
        GvCameraError (with the program's exit status) if it does not get ready in ``timeout_s``."""
        if self._proc is not None:
            raise GvCameraError("gv_feed: already started")
        exe = self.executable or gv_camera_executable()
        self._proc = subprocess.Popen([str(exe), *self.args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=self._stderr, bufsize=0, close_fds=True)
        self._reader = threading.Thread(target=self._read_stdout, name="gv-camera-stdout", daemon=True)
        self._reader.start()
        if not self._ready_event.wait(timeout_s) or self._ready is None:
            try:
                rc = self._proc.wait(1.0)   # it ended (its stdout did), or it is stuck
            except subprocess.TimeoutExpired:
                rc = None
            self._kill()
            why = f"exited with status {rc}" if rc is not None else f"not ready within {timeout_s:.1f} s"
            raise GvCameraError(f"the twin GigE Vision camera ({exe} {' '.join(self.args)}) {why}; its stderr says why")
        self._writer = threading.Thread(target=self._write_stdin, name="gv-camera-feed", daemon=True)
        self._writer.start()
        log.info("twin GigE Vision camera %s on %s:%d (pid %d)", self._ready.get("device_id"),
                 self._ready.get("address"), GVCP_PORT, self._proc.pid)
        return dict(self._ready)

    def stop(self, timeout_s: float = 2.0) -> dict[str, Any]:
        """Lets the writer finish the queue and close the pipe (at most ``timeout_s``), waits for the
        program's last line and its exit (killing it if need be); returns its final counters (empty if
        it gave none). Frames still queued then are counted as not sent (``stopped``)."""
        if self._proc is None:
            return {}
        deadline = time.monotonic() + timeout_s
        left = lambda: max(0.0, deadline - time.monotonic())  # noqa: E731
        with self._lock:
            self._closing = True          # send() queues nothing from now on
        if self._writer is not None:
            try:
                self._queue.put(None, timeout=left())
            except queue.Full:            # the program does not keep up: what waits is not sent
                self._drop_queued()
                self._queue.put(None)
            self._writer.join(left())
            if self._writer.is_alive():   # stuck in a write: the program stopped reading
                log.warning("twin GigE Vision camera (pid %d) stopped reading its frames; killing it", self._proc.pid)
                self._kill()
                self._writer.join(1.0)
        else:
            self._close_stdin()
        self._stopped_event.wait(left())
        try:
            self._proc.wait(max(0.05, left()))
        except subprocess.TimeoutExpired:
            log.warning("twin GigE Vision camera (pid %d) did not stop within %.1f s; killing it",
                        self._proc.pid, timeout_s)
            self._kill()
        self._drop_queued()
        if self._reader is not None:
            self._reader.join(1.0)
        return dict(self._final or {})

    def _drop_queued(self) -> None:
        while True:
            try:
                msg = self._queue.get_nowait()
            except queue.Empty:
                return
            if msg is not None:
                with self._lock:
                    self.not_sent["stopped"] += 1

    def __enter__(self) -> "GvCameraFeed":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ---- frames -----------------------------------------------------------------------------------
    def send(self, message: bytes, wait_s: float = 0.0) -> bool:
        """Queues one camera-frame message (:func:`arcloop.bus.frames.encode_frame`, the bytes the Zenoh
        publication sends), waiting up to ``wait_s`` for room; False (and counted in ``not_sent``) if it
        is not queued. The twin waits (its clock stands still meanwhile): a real camera does not lose a
        frame because the host that simulates it is busy."""
        with self._lock:
            if self._closing or self._proc is None or self._writer is None:
                self.not_sent["stopped"] += 1
                return False
        try:
            self._queue.put(message, timeout=wait_s) if wait_s > 0 else self._queue.put_nowait(message)
        except queue.Full:
            with self._lock:
                self.not_sent["queue_full"] += 1
            return False
        with self._lock:
            self.frames_queued += 1
        return True

    # ---- what it says -----------------------------------------------------------------------------
    @property
    def ready(self) -> dict[str, Any] | None:
        return dict(self._ready) if self._ready else None

    @property
    def address(self) -> str | None:
        return self._ready.get("address") if self._ready else None

    @property
    def device_id(self) -> str | None:
        return self._ready.get("device_id") if self._ready else None

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def status(self) -> dict[str, Any]:
        """JSON-ready: where the camera is, what was sent, what was not, what the camera reports."""
        with self._lock:
            return {"address": self.address, "device_id": self.device_id, "gvcp_port": GVCP_PORT,
                    "running": self.running, "frames_queued": self.frames_queued,
                    "frames_written": self.frames_written, "frames_not_sent": sum(self.not_sent.values()),
                    "not_sent": dict(self.not_sent), "streaming": bool(self._stream.get("streaming", False)),
                    "stream": dict(self._stream), "camera": dict(self._final or self._camera)}

    # ---- threads ----------------------------------------------------------------------------------
    def _write_stdin(self) -> None:
        """The only user of the pipe: writes queued frames until the sentinel, then closes it (the
        program's end of input)."""
        assert self._proc is not None and self._proc.stdin is not None
        fd = self._proc.stdin.fileno()
        broken = False
        while True:
            msg = self._queue.get()
            if msg is None:
                break
            if broken:
                with self._lock:
                    self.not_sent["pipe_error"] += 1
                continue
            try:
                view = memoryview(msg)
                while view:
                    n = os.write(fd, view)
                    view = view[n:]
                with self._lock:
                    self.frames_written += 1
            except OSError as e:   # the program is gone (BrokenPipeError)
                broken = True
                with self._lock:
                    self.not_sent["pipe_error"] += 1
                log.error("twin GigE Vision camera: cannot write a frame to it: %s", e)
        self._close_stdin()

    def _read_stdout(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for raw in self._proc.stdout:
            try:
                msg = json.loads(raw)
            except ValueError:
                log.warning("twin GigE Vision camera: unexpected output %r", raw[:200])
                continue
            with self._lock:
                if msg.get("ready"):
                    self._ready = msg
                elif msg.get("event") == "stream":
                    self._stream = {k: v for k, v in msg.items() if k != "event"}
                    log.info("twin GigE Vision camera: %s %s", "streaming to" if msg.get("streaming") else "idle,",
                             msg.get("destination"))
                elif msg.get("event") == "stats":
                    self._camera = {k: v for k, v in msg.items() if k != "event"}
                elif msg.get("stopped"):
                    self._final = msg
            if msg.get("ready"):
                self._ready_event.set()
            if msg.get("stopped"):
                self._stopped_event.set()
        self._ready_event.set()    # the program ended: whoever waits for it learns now
        self._stopped_event.set()

    def _close_stdin(self) -> None:
        if self._proc is not None and self._proc.stdin is not None:
            try:
                self._proc.stdin.close()
            except OSError:
                pass

    def _kill(self) -> None:
        """SIGKILL and reap. The pipe is closed here only when no writer uses it (a write in flight then
        fails with EPIPE and the writer closes it itself)."""
        if self._proc is None:
            return
        if self._proc.poll() is None:
            self._proc.kill()
        try:
            self._proc.wait(2.0)
        except subprocess.TimeoutExpired:
            pass
        if self._writer is None or not self._writer.is_alive():
            self._close_stdin()
