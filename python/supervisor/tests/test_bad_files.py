"""Bad files and folders end in one line and exit 2, never a traceback (issue 14, item 4)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from arcloop.loop.store import BuildStore, StoreError

REPO = Path(__file__).resolve().parents[3]
PART = REPO / "config" / "parts" / "bent_tube_45.yaml"


def _arcloop(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arcloop", *args], capture_output=True, text=True, timeout=120,
                          cwd=REPO)


def _one_line(r: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


def test_build_out_that_is_a_file_or_under_one(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    r = _arcloop("build", str(PART), "--cell", "twin", "--out", str(afile), "--layers", "1", "--no-live")
    assert r.returncode == 2
    assert _one_line(r) == f"arcloop build: error: {afile}: --out is a file, expected a build folder"
    r = _arcloop("build", str(PART), "--cell", "twin", "--out", str(afile / "sub"), "--layers", "1", "--no-live")
    assert r.returncode == 2
    assert _one_line(r) == f"arcloop build: error: {afile / 'sub'}: cannot make the build folder (Not a directory)"
    assert afile.read_text() == "x"


@pytest.mark.parametrize("content", [b"", b"SQLite format 3\x00" + b"\x00" * 100, bytes(range(256)) * 20])
def test_report_on_a_corrupt_store(tmp_path, content):
    (tmp_path / "build.sqlite").write_bytes(content)
    r = _arcloop("report", str(tmp_path), "--no-plots")
    assert r.returncode == 2
    line = _one_line(r)
    assert line.startswith(f"arcloop report: error: {tmp_path / 'build.sqlite'}: not an arcloop build store (")


def test_store_create_in_a_folder_that_cannot_hold_it(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(StoreError, match=r"afile/build\.sqlite: cannot create the build store \(.+\)"):
        BuildStore.create(afile / "build.sqlite", {})
