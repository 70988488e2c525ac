"""Test support: a network namespace of one's own, for tests of the twin's GigE Vision camera.

GigE Vision fixes the control port (UDP 3956, in Aravis client and camera alike): two cameras on
127.0.0.1 cannot coexist, so tests that start one would collide when run in parallel. A process that
calls :func:`enter_private_network` first thing (single-threaded) gets a loopback of its own, inherited by
the processes it starts, and no other interface any packet could leave by. Without the privilege for a
network namespace (not even inside a user namespace) it takes a machine-wide lock instead, so such
tests run one after the other. Not for production code.
"""
from __future__ import annotations

import ctypes
import fcntl
import os
import socket
import struct

CLONE_NEWNET = 0x40000000
CLONE_NEWUSER = 0x10000000
SIOCGIFFLAGS = 0x8913
SIOCSIFFLAGS = 0x8914
IFF_UP = 0x1
LOCK_PATH = "/tmp/arcloop-gvcp-127.0.0.1.lock"
_lock_fd: int | None = None


def _write(path: str, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)


def enter_private_network() -> bool:
    """True: this process is now in a network namespace of its own with loopback up; False: it holds
    the lock of the shared 127.0.0.1:3956 instead."""
    global _lock_fd
    libc = ctypes.CDLL(None, use_errno=True)
    ok = libc.unshare(CLONE_NEWNET) == 0
    if not ok:
        uid, gid = os.getuid(), os.getgid()
        if libc.unshare(CLONE_NEWUSER | CLONE_NEWNET) == 0:
            _write("/proc/self/setgroups", "deny")
            _write("/proc/self/uid_map", f"0 {uid} 1")
            _write("/proc/self/gid_map", f"0 {gid} 1")
            ok = True
    if ok:
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                req = struct.pack("16sH14x", b"lo", 0)
                flags = struct.unpack("16sH14x", fcntl.ioctl(s, SIOCGIFFLAGS, req))[1]
                fcntl.ioctl(s, SIOCSIFFLAGS, struct.pack("16sH14x", b"lo", flags | IFF_UP))
        except OSError:
            ok = False
    if not ok:
        _lock_fd = os.open(LOCK_PATH, os.O_CREAT | os.O_RDWR, 0o666)
        fcntl.flock(_lock_fd, fcntl.LOCK_EX)
    return ok
