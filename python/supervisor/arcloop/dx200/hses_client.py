"""Client of a DX200's High Speed Ethernet Server (HSES): UDP robot control (10040) and file control (10041).

:class:`HsesClient` has the method names the supervisor's ``ControllerLink`` uses on
:class:`~arcloop.dx200.client.Dx200Client` (``connect``, ``close``, ``svon``, ``start``, ``hold``, ``reset``,
``cancel``, ``rstats`` -> :class:`~arcloop.dx200.client.Rstats`, ``rjseq`` ->
:class:`~arcloop.dx200.client.JobPosition`, ``read_alarm``, ``rposj``, ``upload_job``, ``delete_job``,
``list_jobs``, ``wait_until``), so either can drive a cell; plus ``positions(group)`` (pulses of RB1, RB2,
ST1 ...), ``select_job``, ``set_cycle``, ``read_variable`` / ``write_variable`` (B, I, D, R, S),
``read_file`` / ``write_file`` / ``delete_file`` / ``list_files``.

- Every request has a deadline (``timeout_s``) shared by its attempts (1 + ``retries``): an attempt that
  gets no answer is sent again with a new request id. START is sent once (a repeated START could start a
  job that already ended twice): no answer raises at once.
- Answers are matched by request id: a late answer of an earlier attempt is dropped (``stale_answers``).
  A malformed answer (short, not ``YERC``, sizes that disagree, the wrong data size for the command)
  raises :class:`HsesError` (a :class:`~arcloop.dx200.client.Dx200Error`) naming the device and request.
- A non-zero status raises :class:`HsesRefused` (a :class:`~arcloop.dx200.client.Dx200Refused`, so the
  callers that handle a port-80 refusal handle this one) naming the command, the status and the added
  status in words (unknown codes say so).
- Jobs are validated with :mod:`arcloop.inform` before they are sent, as ``Dx200Client.upload_job`` does
  (:class:`~arcloop.dx200.client.JobRejected`, nothing sent).

Not real-time: a request blocks its caller until the answer or the deadline (one lock per client).
Units: positions in encoder pulses.
"""
from __future__ import annotations

import logging
import socket
import threading
import time
from pathlib import Path

from arcloop.dx200 import hses
from arcloop.dx200.client import Dx200Error, Dx200Refused, JobPosition, JobRejected, Rstats, wait_for_status

log = logging.getLogger("arcloop.dx200.hses_client")

#: the status words' cycle bits -> mode
_CYCLE_BITS = {0x01: "STEP", 0x02: "1_CYCLE", 0x04: "AUTO"}


class HsesError(Dx200Error):
    """HSES transport failure: no answer within the deadline, a malformed answer, a socket error."""


class HsesTimeout(HsesError):
    """No answer within the deadline."""


class HsesRefused(Dx200Refused):
    """The controller answered an HSES request with a non-zero status."""

    def __init__(self, command: str, status: int, added_status: int, device: str = "") -> None:
        super().__init__(command, hses.describe_status(status, added_status) + (f" [{device}]" if device else ""))
        self.status = status
        self.added_status = added_status


class _What:
    """A request's name for messages, formatted only when one is written."""

    __slots__ = ("command", "instance")

    def __init__(self, command: int, instance: int) -> None:
        self.command, self.instance = command, instance

    def __str__(self) -> str:
        return f"{hses.COMMAND_NAMES.get(self.command, 'command')} (0x{self.command:02X} instance {self.instance})"


class HsesClient:
    """One controller's HSES: robot control on ``host:port``, file control on ``host:file_port``.

    Args:
        timeout_s: deadline of one request, all its attempts together (s); a file transfer's deadline
            is ``file_timeout_s`` per packet.
        retries: attempts after the first when no answer comes (not for START).
        validation: ``arcloop.inform.ValidationConfig`` of ``upload_job`` (None: the defaults).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = hses.ROBOT_PORT, file_port: int = hses.FILE_PORT,
                 timeout_s: float = 1.0, retries: int = 2, file_timeout_s: float | None = None,
                 validation=None) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s: expected > 0, got {timeout_s}")
        if retries < 0:
            raise ValueError(f"retries: expected >= 0, got {retries}")
        self.host, self.port, self.file_port = host, port, file_port
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.file_timeout_s = float(file_timeout_s if file_timeout_s is not None else max(timeout_s, 1.0))
        self.validation = validation
        self._sock: socket.socket | None = None
        self._fsock: socket.socket | None = None
        self._lock = threading.RLock()
        self._rid = 0
        self._axes: dict[str, int] = {}    # group -> number of axes (0x74), cached
        self.stale_answers = 0             #: answers dropped: another request id (a late answer)
        self.requests = 0                  #: requests sent (attempts counted once each)

    @classmethod
    def from_config(cls, cfg) -> HsesClient:
        """From ``arcloop.config.ControllerConfig`` (host, hses_port, hses_file_port, timeout_s)."""
        return cls(cfg.host, cfg.hses_port, cfg.hses_file_port, timeout_s=cfg.timeout_s)

    @property
    def device(self) -> str:
        return f"HSES {self.host}:{self.port}"

    # ---- sockets -------------------------------------------------------------------------------------
    def _open(self, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.connect((self.host, port))   # only this peer's datagrams; ICMP "unreachable" becomes an error
        except OSError as e:
            s.close()
            raise HsesError(f"HSES {self.host}:{port}: {e}") from None
        return s

    def connect(self) -> str:
        """Opens the robot-control socket and reads the status once; returns ``HSES host:port``."""
        with self._lock:
            self.close()
            self._sock = self._open(self.port)
            self.rstats()
            return self.device

    def close(self) -> None:
        with self._lock:
            for s in (self._sock, self._fsock):
                if s is not None:
                    try:
                        s.close()
                    except OSError:
                        pass
            self._sock = self._fsock = None

    def __enter__(self) -> HsesClient:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _next_rid(self) -> int:
        self._rid = (self._rid + 1) & 0xFF
        return self._rid

    def _receive(self, sock: socket.socket, rid: int, deadline: float, what: str, device: str) -> hses.Answer | None:
        """The answer with request id ``rid`` before ``deadline`` (None on timeout)."""
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            sock.settimeout(remaining)
            try:
                pkt = sock.recv(4096)
            except socket.timeout:
                return None
            except ConnectionRefusedError:
                raise HsesError(f"{device} {what}: nothing listens there (ICMP port unreachable)") from None
            except OSError as e:
                raise HsesError(f"{device} {what}: {e}") from None
            try:
                ans = hses.decode_answer(pkt)
            except hses.HsesFormatError as e:
                raise HsesError(f"{device} {what}: malformed answer: {e}") from None
            if ans.request_id != rid:
                self.stale_answers += 1
                log.debug("%s %s: dropped an answer with request id %d (expected %d)", device, what,
                          ans.request_id, rid)
                continue
            return ans

    def request(self, command: int, instance: int = 1, attribute: int = 0, service: int = hses.GET_ALL,
                data: bytes = b"", retry: bool = True) -> bytes:
        """One robot-control request; returns the answer's data. Raises :class:`HsesRefused` on a non-zero
        status, :class:`HsesError` on no answer (after the retries) or a malformed one."""
        what = _What(command, instance)
        with self._lock:
            if self._sock is None:
                self._sock = self._open(self.port)
            sock = self._sock
            attempts = 1 + (self.retries if retry else 0)
            t0 = time.monotonic()
            for attempt in range(attempts):
                rid = self._next_rid()
                pkt = hses.encode_request(hses.Request(command, instance, attribute, service, data, rid))
                deadline = t0 + self.timeout_s * (attempt + 1) / attempts
                try:
                    sock.send(pkt)
                except OSError as e:
                    raise HsesError(f"{self.device} {what}: send failed: {e}") from None
                self.requests += 1
                ans = self._receive(sock, rid, deadline, what, self.device)
                if ans is not None:
                    break
                if attempt + 1 < attempts:
                    log.info("%s %s: no answer, sending again (%d of %d)", self.device, what, attempt + 2, attempts)
            else:
                raise HsesTimeout(f"{self.device} {what}: no answer within {self.timeout_s:g} s "
                                f"({attempts} attempt{'s' if attempts > 1 else ''})")
            if not ans.ok:
                raise HsesRefused(str(what), ans.status, ans.added_status, self.device)
            return ans.data

    def _expect(self, data: bytes, size: int, what: str) -> bytes:
        if len(data) != size:
            raise HsesError(f"{self.device} {what}: answer carries {len(data)} data bytes, expected {size}")
        return data

    def _control(self, command: int, instance: int, value: int, retry: bool = True) -> str:
        self.request(command, instance, 1, hses.SET_SINGLE, hses.u32(value), retry=retry)
        return "OK"

    # ---- the Dx200Client names -------------------------------------------------------------------------
    def svon(self, on: bool = True) -> str:
        """Servo power on / off (0x83 instance 2)."""
        return self._control(hses.CMD_HOLD_SERVO, hses.SERVO_INSTANCE, hses.ON if on else hses.OFF)

    def hold(self, on: bool = True) -> str:
        """HOLD on / off (0x83 instance 1)."""
        return self._control(hses.CMD_HOLD_SERVO, hses.HOLD_INSTANCE, hses.ON if on else hses.OFF)

    def hlock(self, on: bool = True) -> str:
        """HLOCK (pendant and I/O operation interlock) on / off (0x83 instance 3)."""
        return self._control(hses.CMD_HOLD_SERVO, hses.HLOCK_INSTANCE, hses.ON if on else hses.OFF)

    def start(self, job: str | None = None) -> str:
        """Selects ``job`` (if given, :meth:`select_job`) and starts the selected job (0x86, sent once)."""
        if job:
            self.select_job(job)
        return self._control(hses.CMD_START, 1, 1, retry=False)

    def select_job(self, name: str, line: int = 0) -> str:
        """Job select (0x87): ``name`` (``.JBI`` dropped) becomes the executing job, from ``line``."""
        if name.upper().endswith(".JBI"):
            name = name[:-4]
        self.request(hses.CMD_JOB_SELECT, 1, 0, hses.SET_ALL, hses.encode_job_select(name, line))
        return "OK"

    def reset(self) -> str:
        """Alarm reset (0x82 instance 1)."""
        return self._control(hses.CMD_RESET, 1, 1)

    def cancel(self) -> str:
        """Error cancel (0x82 instance 2)."""
        return self._control(hses.CMD_RESET, 2, 1)

    def set_cycle(self, mode: str | int) -> str:
        """Cycle mode (0x84): ``STEP``, ``1_CYCLE`` or ``AUTO`` (or 1, 2, 3)."""
        value = hses.CYCLE_MODES.get(str(mode).upper()) if not isinstance(mode, int) else mode
        if value not in hses.CYCLE_MODES.values():
            raise ValueError(f"cycle mode {mode!r}: expected STEP, 1_CYCLE or AUTO (1, 2, 3)")
        return self._control(hses.CMD_CYCLE, hses.CYCLE_INSTANCE, value)

    def rstats(self) -> Rstats:
        """Status read (0x72) as the port-80 RSTATS words (the same bits): ``.flags``, ``.running`` ..."""
        what = "status read"
        data = self._expect(self.request(hses.CMD_STATUS, 1), 8, what)
        return Rstats(*hses.decode_status(data))

    def cycle(self) -> str:
        """The cycle mode the status words show (STEP, 1_CYCLE, AUTO; "" if none)."""
        w1 = self.rstats().word1
        return next((n for b, n in _CYCLE_BITS.items() if w1 & b), "")

    def rjseq(self) -> JobPosition:
        """Executing job read (0x73, master task): the job, its line (NOP = 0) and step."""
        data = self._expect(self.request(hses.CMD_JOB_INFO, 1), hses.JOB_INFO_BYTES, "executing job read")
        info = hses.decode_job_info(data)
        return JobPosition(info.name, info.line, info.step)

    def alarm(self, slot: int = 1) -> hses.Alarm:
        """Alarm read (0x70): the ``slot``-th active alarm (1 the latest; code 0: none)."""
        data = self._expect(self.request(hses.CMD_ALARM, slot), hses.ALARM_BYTES, "alarm read")
        return hses.decode_alarm(data)

    def read_alarm(self) -> str | None:
        """The latest active alarm as ``"<code> <name>"`` (as RALARM answers it), or None."""
        a = self.alarm(1)
        if a.code == 0:
            return None
        return f"{a.code} {a.name}".strip()

    def position(self, group: str | int) -> hses.Position:
        """Position read (0x75) of a control group (``RB1``, ``RB2``, ``ST1`` ... or the instance number)."""
        instance = group if isinstance(group, int) else hses.group_instance(group)
        data = self._expect(self.request(hses.CMD_POSITION, instance), hses.POSITION_BYTES, "position read")
        return hses.decode_position(data)

    def axis_names(self, group: str | int) -> list[str]:
        """Axis configuration read (0x74): the names of the group's axes, in the position record's order."""
        instance = group if isinstance(group, int) else hses.group_instance(group)
        data = self._expect(self.request(hses.CMD_AXIS_CONFIG, instance), 32, "axis configuration read")
        return hses.decode_axis_names(data)

    def positions(self, group: str) -> list[int]:
        """The joints of a control group in pulses (as many as it has axes: 0x74, read once per group)."""
        key = group.upper()
        pos = self.position(key)
        if pos.data_type != hses.PULSE:
            raise HsesError(f"{self.device} position read of {key}: data type {pos.data_type}, expected 0 (pulses)")
        n = self._axes.get(key)
        if n is None:
            n = self._axes[key] = len(self.axis_names(key))
        return list(pos.axes[:n])

    def rposj(self) -> list[int]:
        """RB1's pulses then ST1's, as the emulator's port-80 RPOSJ answers them."""
        return self.positions("RB1") + self.positions("ST1")

    def wait_until(self, predicate, timeout_s: float, period_s: float = 0.05) -> Rstats:
        """Polls the status until ``predicate(rstats)``; raises Dx200Error on timeout."""
        return wait_for_status(self.rstats, predicate, timeout_s, period_s, self.device)

    # ---- variables -------------------------------------------------------------------------------------
    def read_variable(self, kind: str, index: int):
        """B, I, D, R or S variable ``index`` (0x7A .. 0x7D, 0x8C)."""
        k = hses.variable_kind(kind)
        data = self.request(k.command, index, 1, hses.GET_SINGLE)
        try:
            return hses.decode_variable(k.letter, data)
        except ValueError as e:
            raise HsesError(f"{self.device} {k.letter}{index:03d} read: {e}") from None

    def write_variable(self, kind: str, index: int, value) -> None:
        k = hses.variable_kind(kind)
        self.request(k.command, index, 1, hses.SET_SINGLE, hses.encode_variable(k.letter, value))

    def read_variables(self, kind: str, start: int, count: int) -> list:
        """``count`` consecutive B, I, D or R variables from ``start`` in one plural read (0x302 .. 0x305)."""
        k = hses.variable_kind(kind)
        if k.plural is None:
            raise ValueError(f"HSES: no plural command for {k.letter} variables")
        data = self.request(k.plural, start, 0, hses.READ_PLURAL, hses.u32(count))
        if len(data) != 4 + count * k.size:
            raise HsesError(f"{self.device} plural {k.letter} read: {len(data)} data bytes, expected "
                            f"{4 + count * k.size}")
        return [hses.decode_variable(k.letter, data[4 + i * k.size: 4 + (i + 1) * k.size]) for i in range(count)]

    def write_variables(self, kind: str, start: int, values: list) -> None:
        k = hses.variable_kind(kind)
        if k.plural is None:
            raise ValueError(f"HSES: no plural command for {k.letter} variables")
        body = b"".join(hses.encode_variable(k.letter, v) for v in values)
        self.request(k.plural, start, 0, hses.WRITE_PLURAL, hses.u32(len(values)) + body)

    # ---- file control ----------------------------------------------------------------------------------
    @property
    def file_device(self) -> str:
        return f"HSES file {self.host}:{self.file_port}"

    def _file_exchange(self, service: int, arg: str, outgoing: bytes | None = None) -> bytes:
        """One file-control transfer (the whole of it is attempted again on a lost packet); returns the
        data received (list, read) or b""."""
        what = f"{hses.FILE_SERVICE_NAMES.get(service, 'file service')} {arg!r}"
        with self._lock:
            if self._fsock is None:
                self._fsock = self._open(self.file_port)
            last_error: HsesTimeout | None = None
            for attempt in range(1 + self.retries):
                try:
                    return self._transfer(self._fsock, service, arg, outgoing, what)
                except HsesRefused as e:
                    # a write whose last acknowledge was lost stored the file: the retry finds it there
                    if attempt > 0 and service == hses.FILE_LOAD and e.added_status == 0xE28C \
                            and self._transfer(self._fsock, hses.FILE_SAVE, arg, None, what) == outgoing:
                        return b""
                    raise
                except HsesTimeout as e:
                    last_error = e
                    log.info("%s %s: %s; starting over (%d of %d)", self.file_device, what, e, attempt + 2,
                             1 + self.retries)
            assert last_error is not None
            raise last_error

    def _transfer(self, sock: socket.socket, service: int, arg: str, outgoing: bytes | None, what: str) -> bytes:
        rid = self._next_rid()
        dev = self.file_device

        def send(data: bytes, ack: int, block: int) -> None:
            pkt = hses.encode_request(hses.Request(0, 0, 0, service, data, rid, hses.DIVISION_FILE, ack, block))
            try:
                sock.send(pkt)
            except OSError as e:
                raise HsesError(f"{dev} {what}: send failed: {e}") from None

        def answer(step: str) -> hses.Answer:
            ans = self._receive(sock, rid, time.monotonic() + self.file_timeout_s, what, dev)
            if ans is None:
                raise HsesTimeout(f"{dev} {what}: no answer to {step} within {self.file_timeout_s:g} s")
            if not ans.ok:
                raise HsesRefused(what, ans.status, ans.added_status, dev)
            return ans

        try:
            name = arg.encode("ascii")
        except UnicodeEncodeError:
            raise ValueError(f"HSES file name {arg!r}: not ASCII") from None
        send(name, hses.ACK_REQUEST, 0)
        self.requests += 1
        if outgoing is None and service != hses.FILE_LOAD:
            if service == hses.FILE_DELETE:
                answer("the request")
                return b""
            parts, expect = [], 1
            while True:
                ans = answer(f"block {expect}")
                number = ans.block & ~hses.LAST_BLOCK
                if number == expect - 1:          # our acknowledge was lost: the part again
                    send(b"", hses.ACK_ANSWER, ans.block)
                    continue
                if number != expect:
                    raise HsesError(f"{dev} {what}: block {number} arrived, expected {expect}")
                parts.append(ans.data)
                send(b"", hses.ACK_ANSWER, ans.block)
                if ans.block & hses.LAST_BLOCK:
                    return b"".join(parts)
                expect += 1
        answer("the request")
        pieces = hses.chunks(outgoing or b"")
        for i, piece in enumerate(pieces, 1):
            block = i | (hses.LAST_BLOCK if i == len(pieces) else 0)
            send(piece, hses.ACK_ANSWER, block)
            ans = answer(f"block {i}")
            if ans.block != block:
                raise HsesError(f"{dev} {what}: block {block:#x} acknowledged as {ans.block:#x}")
        return b""

    def list_files(self, pattern: str = "*.JBI") -> list[str]:
        """File list (service 0x32) of ``pattern``."""
        return hses.parse_file_list(self._file_exchange(hses.FILE_LIST, pattern))

    def read_file(self, name: str) -> bytes:
        """File read (service 0x16, controller -> PC)."""
        return self._file_exchange(hses.FILE_SAVE, name)

    def write_file(self, name: str, data: bytes) -> None:
        """File write (service 0x15, PC -> controller); a DX200 does not overwrite: delete first."""
        self._file_exchange(hses.FILE_LOAD, name, bytes(data))

    def delete_file(self, name: str) -> None:
        """File delete (service 0x09)."""
        self._file_exchange(hses.FILE_DELETE, name)

    def upload_job(self, name_or_path: str | Path, text: str | None = None, replace: bool = True) -> str:
        """Validates and writes one job (``text``, or the file at ``name_or_path``); returns its file name.

        Raises :class:`~arcloop.dx200.client.JobRejected` if the validator finds an error (nothing is sent)
        or the controller refuses the file; ``replace`` deletes an existing job of that name first."""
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
        if replace:
            self.delete_job(fname)
        try:
            self.write_file(fname, data)
        except HsesRefused as e:
            raise JobRejected(fname, [f"controller: {e.reply}"]) from None
        log.debug("uploaded %s (%d bytes) over HSES", fname, len(data))
        return fname

    def delete_job(self, name: str) -> None:
        """Deletes ``NAME.JBI`` (no error if it is not there)."""
        fname = name if name.upper().endswith(".JBI") else name + ".JBI"
        try:
            self.delete_file(fname)
        except HsesRefused as e:
            if e.added_status not in (0xE2B3, 0xE29C, 0xE2A7):   # not found: nothing to delete
                raise

    def list_jobs(self) -> list[str]:
        return sorted(self.list_files("*.JBI"))
