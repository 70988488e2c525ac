"""Client of a DX200 controller (or the twin's emulator): FTP job upload, port-80 commands, UDP state.

- :class:`Dx200Client`: ``upload_job`` / ``delete_job`` / ``list_jobs`` over FTP into ``JOB`` (user
  ``ftp``); the remote command protocol (``CONNECT Robot_access Keep-Alive:-1``, then per command
  ``HOSTCTRL_REQUEST <CMD> <len>`` -> ``OK: <CMD>`` -> payload -> reply) with ``svon``, ``start``,
  ``hold``, ``reset``, ``cancel``, ``rstats``, ``rposj``, ``delete``. Every socket operation has a
  timeout; a refusal (``NG: ...`` or ``ERROR: nnnn``) raises :class:`Dx200Refused` with the reply.
- Jobs are validated with :mod:`arcloop.inform` before they leave: an invalid job raises
  :class:`JobRejected` and nothing is sent.
- :func:`decode_state` / :func:`encode_state` and :class:`StateReceiver` for the UDP state stream.
  The layout is defined in C++ (``cpp/include/arcloop/dx200_state.h``); this module's struct format
  is tested byte for byte against ``arcloop.core.decode_dx200_state``.
"""
from __future__ import annotations

import ftplib
import io
import logging
import socket
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from arcloop.dx200 import constants as dx

log = logging.getLogger("arcloop.dx200_client")

_STATE_STRUCT = struct.Struct("<34i")
assert _STATE_STRUCT.size == dx.STATE_BYTES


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


# ---- the UDP state packet ------------------------------------------------------------------------
@dataclass
class Dx200State:
    """One state packet (DESIGN.md §5). Joints in pulses and in 0.0001 deg; clock in controller ticks."""
    clock: int = 0
    reserved1: int = 0
    robot1_pulses: np.ndarray = field(default_factory=lambda: np.zeros(6, np.int32))
    robot2_pulses: np.ndarray = field(default_factory=lambda: np.zeros(6, np.int32))
    station_pulses: np.ndarray = field(default_factory=lambda: np.zeros(2, np.int32))
    flags: int = 0
    reserved17: int = 0
    job_line: int = 0
    job_step: int = 0
    robot1_deg_e4: np.ndarray = field(default_factory=lambda: np.zeros(6, np.int32))
    robot2_deg_e4: np.ndarray = field(default_factory=lambda: np.zeros(6, np.int32))
    station_deg_e4: np.ndarray = field(default_factory=lambda: np.zeros(2, np.int32))

    def has(self, flag: int) -> bool:
        return bool(self.flags & flag)

    @property
    def running(self) -> bool:
        return self.has(dx.FLAG_RUNNING)

    @property
    def servo_on(self) -> bool:
        return self.has(dx.FLAG_SERVO_ON)

    def flag_names(self) -> list[str]:
        return [n for f, n in dx.FLAG_NAMES.items() if self.flags & f]

    def robot1_rad(self) -> np.ndarray:
        return np.radians(self.robot1_deg_e4.astype(float) / 1e4)

    def robot2_rad(self) -> np.ndarray:
        return np.radians(self.robot2_deg_e4.astype(float) / 1e4)

    def station_rad(self) -> np.ndarray:
        return np.radians(self.station_deg_e4.astype(float) / 1e4)


def decode_state(data: bytes) -> Dx200State:
    """One 136-byte datagram -> :class:`Dx200State` (ValueError on another size)."""
    if len(data) != dx.STATE_BYTES:
        raise ValueError(f"DX200 state packet must be {dx.STATE_BYTES} bytes, got {len(data)}")
    w = np.array(_STATE_STRUCT.unpack(data), dtype=np.int32)
    sl = lambda r: w[r[0]:r[1]].copy()  # noqa: E731
    return Dx200State(clock=int(w[dx.STATE_CLOCK]), reserved1=int(w[1]),
                      robot1_pulses=sl(dx.STATE_R1_PULSES), robot2_pulses=sl(dx.STATE_R2_PULSES),
                      station_pulses=sl(dx.STATE_S1_PULSES), flags=int(w[dx.STATE_FLAGS]) & 0xFFFFFFFF,
                      reserved17=int(w[17]), job_line=int(w[dx.STATE_JOB_LINE]), job_step=int(w[dx.STATE_JOB_STEP]),
                      robot1_deg_e4=sl(dx.STATE_R1_DEG_E4), robot2_deg_e4=sl(dx.STATE_R2_DEG_E4),
                      station_deg_e4=sl(dx.STATE_S1_DEG_E4))


def encode_state(s: Dx200State) -> bytes:
    """:class:`Dx200State` -> the 136-byte datagram."""
    w = [0] * dx.STATE_WORDS
    w[dx.STATE_CLOCK] = int(s.clock)
    w[1] = int(s.reserved1)
    for (a, b), v in ((dx.STATE_R1_PULSES, s.robot1_pulses), (dx.STATE_R2_PULSES, s.robot2_pulses),
                      (dx.STATE_S1_PULSES, s.station_pulses), (dx.STATE_R1_DEG_E4, s.robot1_deg_e4),
                      (dx.STATE_R2_DEG_E4, s.robot2_deg_e4), (dx.STATE_S1_DEG_E4, s.station_deg_e4)):
        vals = [int(x) for x in np.asarray(v).reshape(-1)]
        if len(vals) != b - a:
            raise ValueError(f"expected {b - a} values for words {a}..{b - 1}, got {len(vals)}")
        w[a:b] = vals
    flags = int(s.flags) & 0xFFFFFFFF
    w[dx.STATE_FLAGS] = flags - (1 << 32) if flags >= (1 << 31) else flags
    w[17] = int(s.reserved17)
    w[dx.STATE_JOB_LINE] = int(s.job_line)
    w[dx.STATE_JOB_STEP] = int(s.job_step)
    return _STATE_STRUCT.pack(*w)


def deg_e4(q_rad: np.ndarray) -> np.ndarray:
    """rad -> the packet's 0.0001 deg integers."""
    return np.rint(np.degrees(np.asarray(q_rad, float)) * 1e4).astype(np.int32)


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
                return decode_state(data)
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

    def wait_until(self, predicate, timeout_s: float, period_s: float = 0.05) -> Rstats:
        """Polls RSTATS until ``predicate(rstats)``; raises Dx200Error on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.rstats()
            if predicate(st):
                return st
            if time.monotonic() > deadline:
                raise Dx200Error(f"controller state {sorted(st.flags)} did not reach the expected state in {timeout_s} s")
            time.sleep(period_s)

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
        from arcloop.inform import check_text

        if text is None:
            p = Path(name_or_path)
            text = p.read_bytes().decode("ascii")
            fname = p.name
        else:
            fname = str(name_or_path)
            if not fname.upper().endswith(".JBI"):
                fname += ".JBI"
        result = check_text(text, fname, self.validation, file_name=fname)
        if not result.ok:
            raise JobRejected(fname, [i.format(fname) for i in result.errors])
        data = text.replace("\r\n", "\n").replace("\n", "\r\n").encode("ascii")
        ftp = self._ftp()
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
        finally:
            try:
                ftp.quit()
            except (OSError, ftplib.Error, EOFError):
                ftp.close()
        log.debug("uploaded %s (%d bytes)", fname, len(data))
        return fname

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
