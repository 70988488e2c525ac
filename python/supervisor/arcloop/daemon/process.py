"""Start, watch and stop the real daemon ``arcloopd`` as a subprocess.

Used by the supervisor (``--cell twin`` starts its own daemon) and by tests. Readiness
is the daemon's liveliness token ``arcloop/<cell>/alive/daemon`` seen from our own
Zenoh session, not a sleep.
"""
from __future__ import annotations

import logging
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from arcloop.bus.keys import Keys
from arcloop.util.paths import daemon_executable

log = logging.getLogger("arcloop.daemon")


class DaemonError(RuntimeError):
    pass


def die_with_parent() -> None:
    """In a child before exec: SIGTERM when the parent dies (PR_SET_PDEATHSIG), so a killed
    supervisor never leaves its daemon or twin running."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except OSError:
        pass


def wait_for_token(session: Any, key: str, present: bool, timeout_s: float) -> bool:
    """Waits until liveliness ``key`` is (present=True) or is not (False) alive.

    Watches with a liveliness subscriber (history on), so a change is seen as it happens.
    """
    import zenoh

    sub = session.liveliness().declare_subscriber(key, zenoh.handlers.FifoChannel(64), history=True)
    try:
        alive = False
        deadline = time.monotonic() + timeout_s
        # History arrives right after declaration; an absent token sends nothing, so
        # "not present" is decided after a short settling time with no PUT seen.
        settle = time.monotonic() + 0.1
        while True:
            sample = sub.handler.try_recv()
            while sample is not None:
                alive = sample.kind == zenoh.SampleKind.PUT
                sample = sub.handler.try_recv()
            now = time.monotonic()
            if alive == present and (present or now >= settle):
                return True
            if now >= deadline:
                return False
            time.sleep(0.005)
    finally:
        sub.undeclare()


class DaemonProcess:
    """``with DaemonProcess(config_path, cell, session) as d:`` runs arcloopd for the block."""

    def __init__(self, config: str | Path, cell: str, session: Any, *, log_level: str = "info",
                 ready_timeout_s: float = 20.0, stderr_path: str | Path | None = None,
                 extra_args: list[str] | None = None, die_with_parent: bool = True) -> None:
        self.config = Path(config)
        self.keys = Keys(cell)
        self.session = session
        self.log_level = log_level
        self.ready_timeout_s = ready_timeout_s
        self.stderr_path = Path(stderr_path) if stderr_path else None
        self.extra_args = extra_args or []
        self.die_with_parent = die_with_parent
        self.proc: subprocess.Popen | None = None
        self._stderr_lines: list[str] = []
        self._reader: threading.Thread | None = None

    @property
    def stderr_text(self) -> str:
        return "".join(self._stderr_lines)

    def start(self) -> "DaemonProcess":
        """Launches the daemon and waits until it is ready (:meth:`launch` then :meth:`wait_ready`)."""
        return self.launch().wait_ready()

    def launch(self) -> "DaemonProcess":
        """Starts the process without waiting for it (a peer it needs at start-up, e.g. the twin's
        camera, can then start beside it); :meth:`wait_ready` waits."""
        cmd = [str(daemon_executable()), "--config", str(self.config), "--log-level", self.log_level,
               *self.extra_args]
        log.debug("starting %s", " ".join(cmd))
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True,
                                     preexec_fn=die_with_parent if self.die_with_parent else None,
                                     # its own session: a Ctrl-C at the terminal reaches the supervisor
                                     # only, which then stops at a layer boundary and stops the daemon
                                     start_new_session=self.die_with_parent)
        self._reader = threading.Thread(target=self._read_stderr, daemon=True)
        self._reader.start()
        return self

    def wait_ready(self) -> "DaemonProcess":
        """Waits up to ready_timeout_s for the daemon's liveliness token; raises DaemonError (with its
        stderr) if it exits or does not declare it in time."""
        assert self.proc is not None, "launch() first"
        deadline = time.monotonic() + self.ready_timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                self._reader.join(2)
                raise DaemonError(f"arcloopd exited with {self.proc.returncode} during start-up: "
                                  f"{self.stderr_text.strip()}")
            if wait_for_token(self.session, self.keys.daemon_alive, True, 0.25):
                return self
        self.kill()
        raise DaemonError(f"arcloopd did not declare {self.keys.daemon_alive} within "
                          f"{self.ready_timeout_s} s: {self.stderr_text.strip()}")

    def _read_stderr(self) -> None:
        assert self.proc is not None and self.proc.stderr is not None
        sink = open(self.stderr_path, "a", encoding="utf-8") if self.stderr_path else None
        try:
            for line in self.proc.stderr:
                self._stderr_lines.append(line)
                if len(self._stderr_lines) > 2000:
                    del self._stderr_lines[:1000]
                if sink:
                    sink.write(line)
                    sink.flush()
        finally:
            if sink:
                sink.close()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGTERM, wait; SIGKILL if it does not stop in time. Returns the exit code."""
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                log.error("arcloopd did not stop within %.1f s; killing it", timeout_s)
                self.kill()
        if self._reader:
            self._reader.join(2)
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)

    def __enter__(self) -> "DaemonProcess":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
