"""A build folder's disk that fills up mid-build: the recording stops first (it keeps room for the store),
then the store's failed write is a pause (exit 3, the robot stopped), and once there is space the build
resumes and completes, every layer built once. Needs a tmpfs mount (root); skipped otherwise."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from arcloop.util.netutil import free_tcp_port

REPO = Path(__file__).resolve().parents[3]


def _mount(path: Path, size: str, remount: bool = False) -> bool:
    opts = f"remount,size={size}" if remount else f"size={size}"
    return subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True).returncode == 0


@pytest.mark.long   # ~40 s: in `make faults`
def test_a_full_disk_pauses_the_build_and_it_resumes_once_there_is_space(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if not _mount(mnt, "1500k"):
        pytest.skip("cannot mount a tmpfs here (not root or no CAP_SYS_ADMIN)")
    try:
        out = mnt / "b"
        build = [sys.executable, "-m", "arcloop", "build", str(REPO / "config" / "parts" / "bent_tube_45.yaml"),
                 "--layers", "4", "--out", str(out), "--live-port", str(free_tcp_port()), "--time-scale", "50"]
        r = subprocess.run(build + ["--json"], capture_output=True, text=True, timeout=240)
        assert r.returncode == 3, r.stderr[-3000:]
        assert f"paused: the disk of {out} is full" in r.stderr and "Traceback" not in r.stderr
        assert "recording stopped" in r.stderr                      # the recording gave way first
        assert _mount(mnt, "64m", remount=True)
        r = subprocess.run([sys.executable, "-m", "arcloop", "build", "--resume", str(out), "--json", "--no-live"],
                           capture_output=True, text=True, timeout=240)
        assert r.returncode == 0, r.stderr[-3000:]
        summary = json.loads(r.stdout.strip().splitlines()[-1])
        assert summary["outcome"] == "complete" and summary["layers"] == 4
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)
