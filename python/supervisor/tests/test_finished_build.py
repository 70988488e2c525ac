"""A finished build's figures stay as they were: resuming it opens no cell and changes no figure, and
its report can be made from read-only media (the store opened read-only)."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

FIGURES = ("planned_layers", "completed_layers", "final_rmse_mm", "max_rmse_mm", "jobs_sent", "speedup_over_real_time",
           "layers")


def _arcloop(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arcloop", *args], capture_output=True, text=True, timeout=120)


def test_resuming_a_finished_build_changes_no_figure_and_starts_nothing(watched_build, tmp_path):
    src, *_ = watched_build
    build = tmp_path / "b"
    shutil.copytree(src, build)
    before = json.loads((build / "report.json").read_text())
    r = _arcloop("build", "--resume", str(build), "--json", "--no-live")
    assert r.returncode == 0, r.stderr
    after = json.loads((build / "report.json").read_text())
    assert {k: after[k] for k in FIGURES} == {k: before[k] for k in FIGURES}
    assert json.loads(r.stdout.strip().splitlines()[-1])["speedup_over_real_time"] == before["speedup_over_real_time"]
    assert not (build / "run" / "arcloopd.log").read_text().count("stopping on") > \
        (src / "run" / "arcloopd.log").read_text().count("stopping on")      # no daemon was started again


def test_a_report_never_writes_the_store_and_can_go_elsewhere(watched_build, tmp_path):
    src, *_ = watched_build
    build = tmp_path / "b"
    shutil.copytree(src, build)
    store = build / "build.sqlite"
    for extra in ("-wal", "-shm"):
        Path(f"{store}{extra}").unlink(missing_ok=True)
    data = store.read_bytes()
    out = tmp_path / "elsewhere"
    r = _arcloop("report", str(build), "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["report"] == str(out / "report.json") and (out / "rmse_per_layer.png").is_file()
    assert store.read_bytes() == data                                   # opened read-only: not a byte changed
    wal = Path(f"{store}-wal")
    assert not wal.exists() or wal.stat().st_size == 0     # a WAL reader's empty file at most, no write


def test_a_report_from_read_only_media(watched_build, tmp_path):
    src, *_ = watched_build
    mnt = tmp_path / "ro"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (not root or no CAP_SYS_ADMIN)")
    try:
        shutil.copytree(src, mnt / "b", ignore=shutil.ignore_patterns("*.mcap"))
        assert subprocess.run(["mount", "-o", "remount,ro", str(mnt)], capture_output=True).returncode == 0
        r = _arcloop("report", str(mnt / "b"))
        assert r.returncode == 2 and "not writable (read-only media?): give --out DIR" in r.stderr
        r = _arcloop("report", str(mnt / "b"), "--out", str(tmp_path / "rep"), "--json")
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["completed_layers"] == json.loads((src / "report.json").read_text())["completed_layers"]
        r = _arcloop("export", str(mnt / "b"), "--format", "csv", "--out", str(tmp_path / "x.csv"))
        assert r.returncode == 0, r.stderr
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
