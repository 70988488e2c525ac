"""Client of a DX200 controller (or the twin's emulator): FTP job upload, port-80 commands, UDP state.

- :class:`Dx200Client`: ``upload_job`` / ``delete_job`` / ``list_jobs`` over FTP into ``JOB`` (user
  ``ftp``); the remote command protocol (``CONNECT Robot_access Keep-Alive:-1``, then per command
  ``HOSTCTRL_REQUEST <CMD> <len>`` -> ``OK: <CMD>`` -> payload -> reply) with ``svon``, ``start``,
  ``hold``, ``reset``, ``cancel``, ``rstats``, ``rposj``, ``delete``, ``rjseq`` (:class:`JobPosition`),
  ``read_alarm``. Every socket operation has a
  timeout; a refusal (``NG: ...`` or ``ERROR: nnnn``) raises :class:`Dx200Refused` with the reply.
- Jobs are validated with :mod:`arcloop.inform` before they leave: an invalid job raises
  :class:`JobRejected` and nothing is sent.
- :class:`StateReceiver` for the UDP state stream; the packet is :mod:`arcloop.dx200.state` (the C++
  codec of ``cpp/include/arcloop/dx200/dx200_state.h``).
"""
from __future__ import annotations

import ftplib
import io
import logging
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from arcloop.dx200 import constants as dx
from arcloop.dx200 import state as dx_state
from arcloop.dx200.state import Dx200State

log = logging.getLogger("arcloop.dx200_client")


class Dx200Error(RuntimeError):
    """Talking to the controller failed (connection, timeout, malformed reply)."""


class Dx200Refused(Dx200Error):
    """The controller answered a request with a refusal (``NG`` / ``ERROR: code``)."""

    def __init__(self, command: str, reply: str) -> None:
        super().__init__(f"controller refused {command}: {reply}")
        self.command = command
        self.reply = reply


class JobRejected(Dx200Error):
    """A job that did not pass the validator (nothing was sent), or that the controller refused."""

    def __init__(self, name: str, messages: list[str]) -> None:
        super().__init__(f"job {name} rejected: " + "; ".join(messages[:8]))
        self.name = name
        self.messages = messages


# ---- the UDP state stream -----------------------------------------------------------------------
class StateReceiver:
    """Receives the UDP state stream on ``host:port`` (port 0: a free one, see :attr:`port`)."""

    def __init__(self, host: str = "127.0.0.1", port: int = dx.STATE_PORT, rcvbuf: int = 1 << 21) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        except OSError:
            pass
        self.sock.bind((host, port))
        self.port = self.sock.getsockname()[1]
        self.bad_packets = 0

    def recv(self, timeout: float | None = 1.0) -> Dx200State | None:
        """The next valid packet, or None on timeout (packets of another size are counted and skipped)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            self.sock.settimeout(remaining)
            try:
                data = self.sock.recv(2048)
            except (socket.timeout, BlockingIOError):
                return None
            try:
                return dx_state.decode(data)
            except ValueError:
                self.bad_packets += 1
                if deadline is not None and time.monotonic() >= deadline:
                    return None

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> StateReceiver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---- the controller client -----------------------------------------------------------------------
@dataclass
class Rstats:
    """RSTATS reply: the two status words and their named bits."""
    word1: int
    word2: int

    @property
    def flags(self) -> set[str]:
        out = {n for b, n in enumerate(dx.RSTATS1_BITS) if self.word1 & (1 << b)}
        out |= {n for b, n in dx.RSTATS2_BITS.items() if self.word2 & (1 << b)}
        return out

    @property
    def running(self) -> bool:
        return "RUNNING" in self.flags

    @property
    def servo_on(self) -> bool:
        return "SERVO_ON" in self.flags

    @property
    def hold(self) -> bool:
        return bool(self.flags & {"HOLD_PENDANT", "HOLD_EXTERNAL", "HOLD_COMMAND"})


@dataclass(frozen=True)
class JobPosition:
    """RJSEQ reply: the job executing (or the one that last executed), its line (NOP = 0) and motion step.
    After a normal end the main job and the line of its END; after a stop, where it stopped."""
    job: str
    line: int
    step: int


def wait_for_status(rstats, predicate, timeout_s: float, period_s: float, who: str) -> Rstats:
    """Calls ``rstats()`` every ``period_s`` until ``predicate`` holds for its answer; Dx200Error naming
    ``who`` and the last flags after ``timeout_s``. One loop for every client (port 80, HSES)."""
    deadline = time.monotonic() + timeout_s
    while True:
        st = rstats()
        if predicate(st):
            return st
        if time.monotonic() > deadline:
            raise Dx200Error(f"{who}: controller state {sorted(st.flags)} did not reach the expected state in "
                             f"{timeout_s} s")
        time.sleep(period_s)


class Dx200Client:
    """One controller: FTP on ``ftp_port``, remote commands on ``command_port``; ``timeout_s`` per request."""

    MAX_REPLY = 4096

    def __init__(self, host: str = "127.0.0.1", command_port: int = dx.COMMAND_PORT, ftp_port: int = 21,
                 ftp_user: str = dx.FTP_USER, ftp_password: str = "", timeout_s: float = 5.0,
                 validation=None) -> None:
        self.host, self.command_port, self.ftp_port = host, command_port, ftp_port
        self.ftp_user, self.ftp_password, self.timeout_s = ftp_user, ftp_password, timeout_s
        self.validation = validation   # arcloop.inform.ValidationConfig or None (defaults)
        self._sock: socket.socket | None = None
        self._buf = b""

    @classmethod
    def from_config(cls, cfg) -> Dx200Client:
        """From ``arcloop.config.ControllerConfig``."""
        return cls(cfg.host, cfg.command_port, cfg.ftp_port, cfg.ftp_user, cfg.ftp_password, cfg.timeout_s)

    # ---- command connection ------------------------------------------------------------------
    def connect(self) -> str:
        """Opens the command connection; returns the server's greeting (``OK: ...``)."""
        self.close()
        try:
            self._sock = socket.create_connection((self.host, self.command_port), timeout=self.timeout_s)
        except OSError as e:
            raise Dx200Error(f"cannot connect to {self.host}:{self.command_port}: {e}") from None
        self._sock.settimeout(self.timeout_s)
        # The header and the payload of a request are small separate writes: no Nagle delay between them.
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buf = b""
        self._send(dx.CONNECT_LINE.encode())
        reply = self._read_reply("CONNECT")
        if not reply.startswith("OK"):
            self.close()
            raise Dx200Refused("CONNECT", reply)
        return reply

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def __enter__(self) -> Dx200Client:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, data: bytes) -> None:
        assert self._sock is not None
        try:
            self._sock.sendall(data)
        except OSError as e:
            self.close()
            raise Dx200Error(f"send to {self.host}:{self.command_port} failed: {e}") from None

    def _read_reply(self, what: str) -> str:
        """One reply: up to CR (a following LF is dropped)."""
        assert self._sock is not None
        deadline = time.monotonic() + self.timeout_s
        while b"\r" not in self._buf:
            if len(self._buf) > self.MAX_REPLY:
                self.close()
                raise Dx200Error(f"{what}: reply longer than {self.MAX_REPLY} bytes without CR")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.close()
                raise Dx200Error(f"{what}: no reply within {self.timeout_s} s")
            self._sock.settimeout(remaining)
            try:
                chunk = self._sock.recv(1024)
            except socket.timeout:
                self.close()
                raise Dx200Error(f"{what}: no reply within {self.timeout_s} s") from None
            except OSError as e:
                self.close()
                raise Dx200Error(f"{what}: connection error: {e}") from None
            if not chunk:
                self.close()
                raise Dx200Error(f"{what}: the controller closed the connection")
            self._buf += chunk
        line, _, rest = self._buf.partition(b"\r")
        self._buf = rest[1:] if rest.startswith(b"\n") else rest
        return line.decode("ascii", "replace").lstrip("\n").strip()

    def command(self, cmd: str, payload: str = "") -> str:
        """Sends one HOSTCTRL_REQUEST; returns the data reply; raises :class:`Dx200Refused` on NG/ERROR."""
        if self._sock is None:
            self.connect()
        data = payload.encode("ascii")
        self._send(f"HOSTCTRL_REQUEST {cmd} {len(data)}\r\n".encode())
        ack = self._read_reply(cmd)
        if not ack.startswith("OK"):
            raise Dx200Refused(cmd, ack)
        if data:
            self._send(data)
        reply = self._read_reply(cmd)
        if reply.startswith("NG") or reply.startswith("ERROR"):
            raise Dx200Refused(cmd, reply)
        return reply

    def svon(self, on: bool = True) -> str:
        return self.command("SVON", "1\r" if on else "0\r")

    def start(self, job: str | None = None) -> str:
        return self.command("START", f"{job}\r" if job else "")

    def hold(self, on: bool = True) -> str:
        return self.command("HOLD", "1\r" if on else "0\r")

    def reset(self) -> str:
        return self.command("RESET")

    def cancel(self) -> str:
        return self.command("CANCEL")

    def delete(self, job: str) -> str:
        """Deletes a job from the controller's memory (the DELETE command)."""
        return self.command("DELETE", f"{job}\r")

    def rstats(self) -> Rstats:
        reply = self.command("RSTATS")
        try:
            a, b = (int(x) for x in reply.split(","))
        except ValueError:
            raise Dx200Error(f"RSTATS: expected 'word1,word2', got {reply!r}") from None
        return Rstats(a, b)

    def rposj(self) -> list[int]:
        """Joint positions in pulses (the emulator returns the 6 robot axes then the 2 station axes)."""
        reply = self.command("RPOSJ")
        try:
            return [int(x) for x in reply.split(",") if x.strip()]
        except ValueError:
            raise Dx200Error(f"RPOSJ: expected comma-separated integers, got {reply!r}") from None

    def rjseq(self) -> JobPosition:
        """The job, line and step the controller is at (RJSEQ, reply ``NAME,line,step``)."""
        reply = self.command("RJSEQ")
        parts = reply.rsplit(",", 2)
        try:
            if len(parts) != 3:
                raise ValueError(reply)
            return JobPosition(parts[0].strip(), int(parts[1]), int(parts[2]))
        except ValueError:
            raise Dx200Error(f"RJSEQ: expected 'NAME,line,step', got {reply!r}") from None

    def read_alarm(self) -> str | None:
        """The active alarm as ``"<code> <text>"`` (RALARM), or None when there is none."""
        reply = self.command("RALARM").strip()
        return None if reply.strip("0") == "" else reply

    def wait_until(self, predicate, timeout_s: float, period_s: float = 0.05) -> Rstats:
        """Polls RSTATS until ``predicate(rstats)``; raises Dx200Error on timeout."""
        return wait_for_status(self.rstats, predicate, timeout_s, period_s, "controller")

    # ---- FTP -----------------------------------------------------------------------------------
    def _ftp(self) -> ftplib.FTP:
        ftp = ftplib.FTP(timeout=self.timeout_s)
        try:
            ftp.connect(self.host, self.ftp_port, timeout=self.timeout_s)
            ftp.login(self.ftp_user, self.ftp_password)
            ftp.cwd(dx.FTP_JOB_DIR)
        except (OSError, ftplib.Error) as e:
            try:
                ftp.close()
            finally:
                raise Dx200Error(f"FTP {self.host}:{self.ftp_port}: {e}") from None
        return ftp

    def upload_job(self, name_or_path: str | Path, text: str | None = None, replace: bool = True) -> str:
        """Validates and uploads one job (``text``, or the file at ``name_or_path``) into ``JOB``.

        Returns the file name on the controller. Raises :class:`JobRejected` if the validator finds an
        error (nothing is sent) or the controller refuses the file."""
        if text is None:
            p = Path(name_or_path)
            text = p.read_bytes().decode("ascii")
            fname = p.name
        else:
            fname = str(name_or_path)
            if not fname.upper().endswith(".JBI"):
                fname += ".JBI"
        return self._upload([(fname, text)], replace)[0]

    def upload_jobs(self, files: dict[str, str], replace: bool = True) -> list[str]:
        """Validates every job of ``files`` (file name -> text), then uploads them in order over one FTP
        session (a layer's jobs: one login instead of one per file). Returns the file names on the
        controller. Raises :class:`JobRejected` if the validator finds an error in any of them (nothing
        is sent) or the controller refuses a file (the files before it are uploaded)."""
        named = [(str(n) if str(n).upper().endswith(".JBI") else f"{n}.JBI", text) for n, text in files.items()]
        return self._upload(named, replace)

    def _upload(self, files: list[tuple[str, str]], replace: bool) -> list[str]:
        from arcloop.inform import check_text

        staged: list[tuple[str, bytes]] = []
        for fname, text in files:
            result = check_text(text, fname, self.validation, file_name=fname)
            if not result.ok:
                raise JobRejected(fname, [i.format(fname) for i in result.errors])
            staged.append((fname, text.replace("\r\n", "\n").replace("\n", "\r\n").encode("ascii")))
        if not staged:
            return []
        ftp = self._ftp()
        try:
            for fname, data in staged:
                try:
                    if replace:
                        try:
                            ftp.delete(fname)
                        except ftplib.error_perm:
                            pass  # not there yet
                    try:
                        ftp.storbinary(f"STOR {fname}", io.BytesIO(data))
                    except ftplib.Error as e:
                        raise JobRejected(fname, [f"controller: {e}"]) from None
                except (OSError, EOFError) as e:
                    raise Dx200Error(f"FTP upload of {fname} failed: {e}") from None
                log.debug("uploaded %s (%d bytes)", fname, len(data))
        finally:
            try:
                ftp.quit()
            except (OSError, ftplib.Error, EOFError):
                ftp.close()
        return [fname for fname, _ in staged]

    def delete_job(self, name: str) -> None:
        """Deletes ``NAME.JBI`` from ``JOB`` over FTP (no error if it is not there)."""
        fname = name if name.upper().endswith(".JBI") else name + ".JBI"
        ftp = self._ftp()
        try:
            ftp.delete(fname)
        except ftplib.error_perm:
            pass
        finally:
            try:
                ftp.quit()
            except (OSError, ftplib.Error, EOFError):
                ftp.close()

    def list_jobs(self) -> list[str]:
        ftp = self._ftp()
        try:
            return sorted(ftp.nlst())
        finally:
            try:
                ftp.quit()
            except (OSError, ftplib.Error, EOFError):
                ftp.close()
