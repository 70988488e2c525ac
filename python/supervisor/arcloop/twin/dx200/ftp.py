"""The emulator's FTP server (pyftpdlib) over a :class:`~.jobs.JobStore`: user ``ftp``, folder ``JOB``.

The FTP root holds only ``JOB`` (any case). Its listing, RETR, SIZE, MDTM and DELE go to the job
store; STOR receives into a staging file and, once the transfer is complete, hands the bytes to
``store.put``: a job the store refuses is answered ``550 JOB REJECTED <file>: <line>: <problem> ...``
instead of ``226``, the way the controller refuses a job it cannot load (an optional ``refuse`` hook can
refuse a file before the store sees it: the twin's ftp-refuse fault). Only ``<name>.JBI`` files, only
in ``JOB``; no APPE, STOU or MKD.
"""
from __future__ import annotations

import errno
import io
import logging
import os
import shutil
import stat
import tempfile
import threading
import time
import warnings
from typing import Callable

with warnings.catch_warnings():   # pyftpdlib is built on asyncore / asynchat, deprecated in Python 3.11
    warnings.filterwarnings("ignore", "The (asyncore|asynchat) module is deprecated", DeprecationWarning)
    from pyftpdlib.authorizers import DummyAuthorizer
    from pyftpdlib.filesystems import AbstractedFS
    from pyftpdlib.handlers import DTPHandler, FTPHandler
    from pyftpdlib.ioloop import IOLoop
    from pyftpdlib.servers import FTPServer

from arcloop.twin.dx200.jobs import SUFFIX, JobStore

log = logging.getLogger("arcloop.twin.dx200.ftp")


class _JobReader(io.BytesIO):
    """A stored job opened for RETR (pyftpdlib reads ``name`` and ``closed``)."""

    def __init__(self, data: bytes, name: str) -> None:
        super().__init__(data)
        self.name = name


class JobFtpServer:
    """An FTP server on ``host:port`` (0: a free one, see :attr:`port`) serving ``store`` as ``JOB``."""

    def __init__(self, store: JobStore, host: str, port: int, password: str = "",
                 refuse: Callable[[str], str | None] | None = None, user: str = "ftp") -> None:
        # pyftpdlib logs every session at INFO on its own logger: keep it to warnings unless arcloop debugs
        if not logging.getLogger("arcloop").isEnabledFor(logging.DEBUG):
            logging.getLogger("pyftpdlib").setLevel(logging.WARNING)
        self.store = store
        self.refuse = refuse    #: refuse(file_name) -> why | None, asked before a received file is stored
        self.refused_uploads = 0
        self._root = tempfile.mkdtemp(prefix="arcloop-dx200-ftp-")
        staging = os.path.join(self._root, "JOB")
        os.mkdir(staging)
        server = self

        def job_name(path: str) -> str | None:
            """The job file name of an FTP file system path in JOB, else None."""
            if os.path.realpath(os.path.dirname(path)) != staging:
                return None
            name = os.path.basename(path)
            return name if name.upper().endswith(SUFFIX) else None

        def job_stat(name: str) -> os.stat_result:
            text = store.get(name)
            if text is None:
                raise FileNotFoundError(errno.ENOENT, "No such file", name)
            now = int(time.time())
            return os.stat_result((stat.S_IFREG | 0o644, 0, 0, 1, 0, 0, len(text), now, now, now))

        class ControllerFS(AbstractedFS):
            def ftp2fs(self, ftppath):
                parts = [x for x in self.ftpnorm(ftppath).split("/") if x]
                if parts and parts[0].upper() == "JOB":
                    return os.path.normpath(os.path.join(staging, *parts[1:]))
                return super().ftp2fs(ftppath)

            def chdir(self, path):
                # pyftpdlib's os.chdir would move the whole process (the twin's threads with it)
                if not os.path.isdir(path):
                    raise FileNotFoundError(errno.ENOENT, "No such directory", path)
                self.cwd = self.fs2ftp(path)

            def listdir(self, path):
                if os.path.realpath(path) == staging:
                    return store.names()
                return super().listdir(path)

            def open(self, filename, mode):
                name = job_name(filename)
                if name is not None and "r" in mode and "+" not in mode:
                    text = store.get(name)
                    if text is None:
                        raise FileNotFoundError(errno.ENOENT, "No such file", filename)
                    return _JobReader(text.encode("ascii"), filename)
                return super().open(filename, mode)   # STOR: the staging file

            def stat(self, path):
                name = job_name(path)
                return job_stat(name) if name is not None else super().stat(path)

            lstat = stat

            def isfile(self, path):
                name = job_name(path)
                return store.get(name) is not None if name is not None else super().isfile(path)

            def lexists(self, path):
                return self.isfile(path) or super().lexists(path)

            def getsize(self, path):
                return self.stat(path).st_size

            def getmtime(self, path):
                return self.stat(path).st_mtime

            def remove(self, path):
                name = job_name(path)
                if name is None:
                    raise PermissionError(errno.EPERM, "Only JOB/<name>.JBI can be deleted", path)
                if not store.delete(name):
                    raise FileNotFoundError(errno.ENOENT, "No such file", path)

        class JobDTP(DTPHandler):
            def close(self):
                fobj = self.file_obj
                if not self._closed and self.receive and fobj is not None:
                    if not fobj.closed:
                        fobj.close()
                    resp = getattr(self, "_resp", None)
                    if self.transfer_finished and resp and resp[0].startswith("226"):
                        problems = server._submit(fobj.name)
                        if problems:
                            msg = " | ".join(problems[:3]).replace("\r", " ").replace("\n", " ")
                            self._resp = (f"550 JOB REJECTED {msg}"[:480], log.info)
                    else:
                        _remove(fobj.name)   # an aborted upload leaves nothing behind
                super().close()

        class ControllerFTPHandler(FTPHandler):
            dtp_handler = JobDTP
            abstracted_fs = ControllerFS
            banner = "DX200 FTP server (arcloop twin) ready."
            timeout = 60

            def ftp_STOR(self, file, mode="w"):
                if job_name(file) is None:
                    self.respond("550 Only JOB/<name>.JBI can be stored.")
                    return None
                return super().ftp_STOR(file, mode)

            def ftp_APPE(self, file):
                self.respond("550 APPE is not supported by the controller.")

            def ftp_STOU(self, line):
                self.respond("550 STOU is not supported by the controller.")

        auth = DummyAuthorizer()
        # The only login (no anonymous user): who may replace a job is who knows the cell YAML's password.
        auth.add_user(user, password, self._root, perm="elrdw")
        ControllerFTPHandler.authorizer = auth
        self._server = FTPServer((host, port), ControllerFTPHandler, ioloop=IOLoop())  # own loop per emulator
        self._server.max_cons = 8
        self._server.max_cons_per_ip = 8
        self.port: int = self._server.socket.getsockname()[1]
        self._served = False

    def _submit(self, staged: str) -> list[str]:
        """Hands a received file to the store; returns the problems that refused it."""
        try:
            with open(staged, "rb") as f:
                data = f.read()
        except OSError as e:
            problems = [f"cannot read the upload: {e}"]
        else:
            name = os.path.basename(staged)
            try:
                why = self.refuse(name) if self.refuse is not None else None
            except Exception:  # a broken hook must not take the FTP server down
                log.exception("upload hook failed; %s accepted", name)
                why = None
            problems = [f"{name}: {why}"] if why else self.store.put(name, data)
        _remove(staged)
        if problems:
            self.refused_uploads += 1
        return problems

    def serve(self, stop: threading.Event) -> None:
        """Serves until ``stop`` is set, then closes every connection (run it on its own thread)."""
        self._served = True
        try:
            while not stop.is_set():
                # one poll of at most 50 ms, answered as soon as a socket is ready: a fixed sleep here
                # delayed every reply of an upload's ~10 exchanges (~0.1 s per upload, issue 15)
                self._server.ioloop.loop(timeout=0.05, blocking=False)
        finally:
            self._server.close_all()

    def close(self) -> None:
        """After :meth:`serve` returned (or if it never ran): closes the server, removes its root."""
        if not self._served:
            self._server.close_all()
        shutil.rmtree(self._root, ignore_errors=True)


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass
