"""The emulated controller's job memory (its ``JOB`` folder): put / get / list / delete job files.

Every job is parsed and validated with :mod:`arcloop.inform` before it is stored, the way the
controller refuses a job it cannot load; what is stored is the file exactly as it arrived. The FTP
server (:mod:`.ftp`) and the controller (START, CALL, DELETE) both use only this interface. Files live
in one directory, matched by name without regard to case (``AAA`` is ``aaa.JBI``), written atomically
so a job being replaced is never read half written.
"""
from __future__ import annotations

import logging
from pathlib import Path

from arcloop.inform import CheckResult, Job, ValidationConfig, check_text
from arcloop.util.atomic import write_bytes

log = logging.getLogger("arcloop.twin.dx200.jobs")

MAX_JOB_BYTES = 8 << 20
SUFFIX = ".JBI"


class Refusal(Exception):
    """The controller refuses a request: replied as ``ERROR: <code> <text>``."""

    def __init__(self, code: int, text: str) -> None:
        super().__init__(f"{code} {text}")
        self.code = code
        self.text = text


def file_name_of(name: str) -> str:
    """``AAA`` or ``AAA.JBI`` -> ``AAA.JBI``."""
    return name if name.upper().endswith(SUFFIX) else name + SUFFIX


class JobStore:
    """The controller's ``JOB`` folder in ``directory``; ``validation`` is the controller's job check."""

    def __init__(self, directory: str | Path, validation: ValidationConfig) -> None:
        self.directory = Path(directory).resolve()
        self.directory.mkdir(parents=True, exist_ok=True)
        self.validation = validation

    def check(self, text: str, file_name: str) -> CheckResult:
        """Parse + validate as the controller does at upload and at START."""
        return check_text(text, file_name, self.validation, file_name=file_name)

    def _path(self, name: str) -> Path | None:
        want = file_name_of(name).upper()
        try:
            for p in self.directory.iterdir():
                if p.name.upper() == want and p.is_file():
                    return p
        except OSError:
            return None
        return None

    def put(self, file_name: str, data: bytes) -> list[str]:
        """Stores ``data`` as ``file_name`` (``<name>.JBI``) if it is a valid job; returns the problems
        that refused it (``<file>: <line>: <problem>``), empty when it was stored."""
        if not file_name.upper().endswith(SUFFIX) or Path(file_name).name != file_name:
            return [f"{file_name}: only <name>{SUFFIX} in JOB"]
        if len(data) > MAX_JOB_BYTES:
            return [f"{file_name}: larger than {MAX_JOB_BYTES} bytes"]
        try:
            text = data.decode("ascii")
        except UnicodeDecodeError:
            return [f"{file_name}: not ASCII text"]
        res = self.check(text, file_name)
        if not res.ok:
            return [i.format(file_name) for i in res.errors]
        old = self._path(file_name)
        write_bytes(old if old is not None else self.directory / file_name, data)
        return []

    def get(self, name: str) -> str | None:
        """The text of job ``name`` (with or without ``.JBI``), or None if there is none."""
        p = self._path(name)
        if p is None:
            return None
        try:
            return p.read_bytes().decode("ascii")
        except (OSError, UnicodeDecodeError):
            return None

    def names(self) -> list[str]:
        """File names of the stored jobs (``AAA.JBI``), sorted."""
        try:
            return sorted(p.name for p in self.directory.iterdir()
                          if p.is_file() and p.name.upper().endswith(SUFFIX) and not p.name.startswith("."))
        except OSError:
            return []

    def delete(self, name: str) -> bool:
        """Removes job ``name``; False if there was none."""
        p = self._path(name)
        if p is None:
            return False
        try:
            p.unlink()
        except FileNotFoundError:
            return False
        return True

    def job(self, name: str) -> Job:
        """Job ``name`` parsed and validated (Refusal 2090 if absent, 2100 if unreadable or invalid)."""
        p = self._path(name)
        if p is None:
            raise Refusal(2090, f"job {name} not found")
        try:
            text = p.read_bytes().decode("ascii")
        except (OSError, UnicodeDecodeError) as e:
            raise Refusal(2100, f"job {name} cannot be read: {e}") from None
        res = self.check(text, p.name)
        if not res.ok or res.job is None:
            raise Refusal(2100, f"job {name} invalid: {res.messages()[0] if res.messages() else ''}")
        return res.job
