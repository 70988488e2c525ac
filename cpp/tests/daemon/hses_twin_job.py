"""Runs one short RB1 job on the twin's DX200 emulator over its port-80 commands and FTP (the
ethernet path, independent of HSES), for hses_state_poller_test.cpp and bench/hses_poll_bench.py.

usage: hses_twin_job.py COMMAND_PORT FTP_PORT; prints "started" once the job runs and "done" when it
has ended (about 2.3 s at time scale 1).
"""
from __future__ import annotations

import sys
import time

from arcloop.dx200.client import Dx200Client

JOB = "\r\n".join([
    "/JOB", "//NAME HSESPOLL", "//POS", "///NPOS 2,0,0,0,0,0", "///TOOL 0", "///POSTYPE PULSE", "///PULSE",
    "C00000=30000,20000,-15000,10000,-12000,8000", "C00001=0,0,0,0,0,0",
    "//INST", "///DATE 2026/12/15 08:00", "///ATTR SC,RW", "///GROUP1 RB1", "NOP",
    "MOVJ C00000 VJ=10.0", "MOVJ C00001 VJ=10.0", "END", ""])


def main() -> int:
    command_port, ftp_port = int(sys.argv[1]), int(sys.argv[2])
    with Dx200Client("127.0.0.1", command_port, ftp_port) as c:
        c.upload_job("HSESPOLL", JOB)
        c.svon(True)
        c.start("HSESPOLL")
        print("started", flush=True)
        t0 = time.monotonic()
        while c.rstats().running or time.monotonic() - t0 < 0.3:
            if time.monotonic() - t0 > 60:
                print("timeout", flush=True)
                return 1
            time.sleep(0.02)
    print("done", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
