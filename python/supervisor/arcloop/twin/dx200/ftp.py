"""The emulator's FTP server (pyftpdlib): user ``ftp``, the controller's ``JOB`` directory.

The FTP root is a directory that holds only ``JOB``; ``/JOB`` is mapped onto the emulator's jobs
directory. Only ``.JBI`` files may be stored or deleted, only in ``JOB``. A finished upload is parsed
and validated with :mod:`arcloop.inform` before the reply: an invalid job is deleted and the client
gets ``550 JOB REJECTED <file>: <line>: <problem> ...`` instead of ``226``.
"""
from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from pyftpdlib.authorizers import DummyAuthorizer
from pyftpdlib.filesystems import AbstractedFS
from pyftpdlib.handlers import DTPHandler, FTPHandler
from pyftpdlib.ioloop import IOLoop
from pyftpdlib.servers import FTPServer

if TYPE_CHECKING:
    from arcloop.twin.dx200.emulator import Dx200Emulator

log = logging.getLogger("arcloop.twin.dx200_ftp")
MAX_JOB_BYTES = 8 << 20


def make_ftp_server(emu: Dx200Emulator, host: str, port: int) -> FTPServer:
    # pyftpdlib logs every session at INFO on its own logger: keep it to warnings unless arcloop debugs
    if not logging.getLogger("arcloop").isEnabledFor(logging.DEBUG):
        logging.getLogger("pyftpdlib").setLevel(logging.WARNING)
    root_tmp = tempfile.mkdtemp(prefix="arcloop-dx200-ftp-")
    (Path(root_tmp) / "JOB").mkdir()
    jobs = os.path.realpath(emu.jobs_dir)

    def under_jobs(path: str) -> bool:
        p = os.path.realpath(path)
        return p == jobs or p.startswith(jobs + os.sep)

    class ControllerFS(AbstractedFS):
        def ftp2fs(self, ftppath):
            p = self.ftpnorm(ftppath)
            parts = [x for x in p.split("/") if x]
            if parts and parts[0].upper() == "JOB":
                return os.path.normpath(os.path.join(jobs, *parts[1:]))
            return super().ftp2fs(ftppath)

        def fs2ftp(self, fspath):
            p = os.path.normpath(fspath if os.path.isabs(fspath) else os.path.join(self.root, fspath))
            if p == jobs or p.startswith(jobs + os.sep):
                return "/JOB" + p[len(jobs):].replace(os.sep, "/")
            return super().fs2ftp(fspath)

        def validpath(self, path):
            return under_jobs(path) or super().validpath(path)

    class JobDTP(DTPHandler):
        def close(self):
            resp = getattr(self, "_resp", None)
            fobj = self.file_obj
            if (not self._closed and self.receive and self.transfer_finished and fobj is not None
                    and resp and resp[0].startswith("226")):
                if not fobj.closed:
                    fobj.close()
                name = fobj.name
                problem = None
                try:
                    data = Path(name).read_bytes()
                    if len(data) > MAX_JOB_BYTES:
                        problem = [f"{os.path.basename(name)}: larger than {MAX_JOB_BYTES} bytes"]
                    else:
                        try:
                            text = data.decode("ascii")
                        except UnicodeDecodeError:
                            problem = [f"{os.path.basename(name)}: not ASCII text"]
                        else:
                            res = emu.check_job_text(text, os.path.basename(name))
                            if not res.ok:
                                problem = [i.format(os.path.basename(name)) for i in res.errors]
                except OSError as e:
                    problem = [f"cannot read the upload: {e}"]
                if problem:
                    emu.refused_uploads += 1
                    try:
                        os.remove(name)
                    except OSError:
                        pass
                    msg = " | ".join(problem[:3]).replace("\r", " ").replace("\n", " ")
                    self._resp = (f"550 JOB REJECTED {msg}"[:480], log.info)
            super().close()

    class ControllerFTPHandler(FTPHandler):
        dtp_handler = JobDTP
        abstracted_fs = ControllerFS
        banner = "DX200 FTP server (arcloop twin) ready."
        timeout = 60

        def _job_file(self, path: str) -> bool:
            return under_jobs(os.path.dirname(path)) and os.path.realpath(os.path.dirname(path)) == jobs \
                and path.upper().endswith(".JBI")

        def ftp_STOR(self, file, mode="w"):
            if not self._job_file(file):
                self.respond("550 Only JOB/<name>.JBI can be stored.")
                return None
            return super().ftp_STOR(file, mode)

        def ftp_APPE(self, file):
            self.respond("550 APPE is not supported by the controller.")

        def ftp_STOU(self, line):
            self.respond("550 STOU is not supported by the controller.")

        def ftp_DELE(self, path):
            if not self._job_file(path):
                self.respond("550 Only JOB/<name>.JBI can be deleted.")
                return None
            return super().ftp_DELE(path)

    auth = DummyAuthorizer()
    auth.add_user("ftp", emu.ftp_password, root_tmp, perm="elrdw")
    ControllerFTPHandler.authorizer = auth
    server = FTPServer((host, port), ControllerFTPHandler, ioloop=IOLoop())  # own loop per emulator
    server.max_cons = 8
    server.max_cons_per_ip = 8
    server.arcloop_root = root_tmp  # removed by Dx200Emulator.stop()
    return server
