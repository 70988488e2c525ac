"""The command line as an operator and a script see it: rich output on a terminal (a pty from the `pty`
module) and plain lines elsewhere, a closed pipe (`| head`) without a traceback, `--json` that parses,
the common options on nested subcommands, the defaults in every help."""
from __future__ import annotations

import io
import json
import os
import pty
import select
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from arcloop.util.console import LayerProgress

REPO = Path(__file__).resolve().parents[3]
ENV = {**os.environ, "COLUMNS": "100", "TERM": "xterm-256color"}


def _arcloop(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arcloop", *args], capture_output=True, text=True, timeout=60,
                          cwd=REPO, env=ENV, **kw)


def _in_pty(*args: str, timeout_s: float = 60.0) -> tuple[int, str]:
    """Runs arcloop with stdin/stdout/stderr on a pseudo-terminal; (exit code, everything it wrote)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "arcloop", *args], stdin=slave, stdout=slave, stderr=slave,
                            cwd=REPO, env=ENV, close_fds=True)
    os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            r, _, _ = select.select([master], [], [], 0.1)
            if r:
                try:
                    data = os.read(master, 65536)
                except OSError:   # EIO: the child closed the terminal
                    break
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    return proc.returncode, b"".join(chunks).decode(errors="replace")


@pytest.fixture
def build_copy(watched_build, tmp_path) -> Path:
    """The watched build's store in a folder of its own (report writes report.json beside it)."""
    d = tmp_path / "copy"
    d.mkdir()
    shutil.copy(watched_build[0] / "build.sqlite", d / "build.sqlite")
    return d


def test_report_draws_a_table_on_a_terminal_and_plain_lines_in_a_pipe(build_copy):
    rc, screen = _in_pty("report", str(build_copy), "--no-plots")
    assert rc == 0, screen
    assert "\x1b[" in screen or "┃" in screen or "│" in screen          # rich: escape codes / box drawing
    assert "completed_layers" in screen
    r = _arcloop("report", str(build_copy), "--no-plots")
    assert r.returncode == 0, r.stderr
    assert "\x1b[" not in r.stdout and "│" not in r.stdout
    assert r.stdout.splitlines()[0] == f"report of {build_copy}"
    assert "  completed_layers: 3" in r.stdout.splitlines()


@dataclass
class _Outcome:
    layer: int
    rmse_mm: float | None
    missing: int


def test_layer_progress_is_a_bar_on_a_terminal_and_lines_elsewhere():
    master, slave = pty.openpty()
    try:
        with open(slave, "w", closefd=False) as tty:
            bar = LayerProgress(3, stream=tty)
            for i in range(3):
                bar(_Outcome(i, 0.5, 0), 3)
            bar.close()
        chunks = []
        while select.select([master], [], [], 0.5)[0]:   # everything rich wrote, in as many reads as it takes
            chunks.append(os.read(master, 65536))
        screen = b"".join(chunks).decode(errors="replace")
    finally:
        os.close(slave)
        os.close(master)
    assert "\x1b[" in screen and "3/3" in screen
    plain = io.StringIO()
    bar = LayerProgress(3, stream=plain)
    for i in range(3):
        bar(_Outcome(i, 0.5 if i else None, i), 3)
    lines = plain.getvalue().splitlines()
    assert lines == [f"layer {i + 1}/3  rmse {'n/a' if i == 0 else '0.50 mm'}  missing {i}  eta 0:00" for i in range(3)]
    assert "\x1b" not in plain.getvalue() and "\r" not in plain.getvalue()


def test_a_closed_pipe_ends_quietly():
    # the reader is gone before the first write: every write fails with EPIPE (deterministic, unlike `| head`)
    proc = subprocess.Popen([sys.executable, "-m", "arcloop", "config", "schema"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=REPO, env=ENV)
    proc.stdout.close()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 141
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err.decode()
    # and through a shell pipeline, as an operator types it
    r = subprocess.run(f"{sys.executable} -m arcloop config schema --kind part | head -2", shell=True,
                       capture_output=True, text=True, cwd=REPO, env=ENV, timeout=60)
    assert len(r.stdout.splitlines()) == 2 and "Traceback" not in r.stderr


def test_json_outputs_parse(build_copy):
    r = _arcloop("report", str(build_copy), "--no-plots", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["completed_layers"] == 3 and rep["planned_layers"] == 3
    for f, kind in (("config/cell.yaml", "cell"), ("config/parts/bent_tube_45.yaml", "part"),
                    ("config/process/er4043_160ipm_hot.yaml", "process")):
        r = _arcloop("config", "check", f)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["kind"] == kind
    r = _arcloop("fit", "fixtures/rpi_bent_tube/cold_calibration.csv", "--json")
    fit = json.loads(r.stdout)
    assert fit["columns"] == {"speed": "torch_speed_mm_s", "height": "bead_height_mm"}
    assert [o["line"] for o in fit["outlier_rows"]] == [2, 19]


def test_a_bad_part_file_is_one_line_naming_the_key(tmp_path):
    bad = tmp_path / "part.yaml"
    bad.write_text("name: x\npath: {kind: circle, diameter_mm: 50, segments: 50}\nangle_deg: -3\n")
    r = _arcloop("config", "check", str(bad))
    assert r.returncode == 2 and r.stderr.splitlines() == [
        f"arcloop config: error: {bad}: angle_deg: the total bend must be positive, got -3.0"]


def test_common_options_on_nested_subcommands_and_defaults_in_help():
    from arcloop.cli import build_parser

    p = build_parser()
    assert p.parse_args(["--log-level", "debug", "cell", "check"]).log_level == "debug"   # not undone below
    assert p.parse_args(["cell", "check", "--log-level", "warning"]).log_level == "warning"
    assert p.parse_args(["twin", "dx200", "-v"]).verbose == 1
    assert p.parse_args(["twin", "calibrate", "--config", "x.yaml"]).config == "x.yaml"
    r = _arcloop("twin", "dx200", "--help")
    assert "--log-level" in r.stdout and "-v, --verbose" in r.stdout
    r = _arcloop("build", "--help")
    flat = " ".join(r.stdout.split())
    assert "(default: 20.0)" in flat and "(default: closed)" in flat and "(default: 0)" in flat
    assert flat.count("(default: info)") == 1
    r = _arcloop("export", "--help")
    assert "(default: parquet)" in " ".join(r.stdout.split())


def test_a_build_on_a_terminal_draws_a_bar_and_a_table_and_no_live_still_records(tmp_path):
    out = tmp_path / "b"
    rc, screen = _in_pty("build", "config/parts/bent_tube_45.yaml", "--cell", "twin", "--out", str(out), "--layers",
                         "2", "--time-scale", "100", "--no-live", timeout_s=120)
    assert rc == 0, screen[-3000:]
    assert "━" in screen and "\x1b[" in screen                          # the rich bar
    assert "build complete" in screen and "│ complete" in screen        # the summary table
    assert "live view on" not in screen and "Traceback" not in screen
    assert (out / "build.mcap").is_file() and not list(out.glob(".*.tmp"))


def test_twin_calibrate_refuses_to_replace_a_file_before_fitting(tmp_path):
    existing = tmp_path / "plant.yaml"
    existing.write_text("keep: me\n")
    t0 = time.monotonic()
    r = _arcloop("twin", "calibrate", "--out", str(existing))
    assert r.returncode == 2 and time.monotonic() - t0 < 30          # refused up front, not after the fit
    assert r.stderr.splitlines() == [f"arcloop twin calibrate: error: {existing} exists: give --overwrite to "
                                     f"replace it, or another --out"]
    assert existing.read_text() == "keep: me\n"
    r = _arcloop("twin", "calibrate", "--help")
    assert "plant.calibrated.yaml" in r.stdout and "--overwrite" in r.stdout
