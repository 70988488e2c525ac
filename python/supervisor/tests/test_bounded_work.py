"""No input makes a command run for minutes: the sizes each refuses, with a one-line error naming the
file and the limit, and the large but legal input each still takes in bounded time (issue 14, item 6)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from arcloop.commands import fit as fit_cmd
from arcloop.config.part import MAX_SEGMENTS
from arcloop.config.schema import ConfigError
from arcloop.inform import check_text
from arcloop.inform.validate import ValidationConfig

REPO = Path(__file__).resolve().parents[3]


def _arcloop(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arcloop", *args], capture_output=True, text=True, timeout=60)


def test_a_part_with_more_segments_than_the_limit_is_refused_before_planning(tmp_path):
    data = yaml.safe_load((REPO / "config" / "parts" / "bent_tube_90.yaml").read_text())
    data["path"]["segments"] = 100_000_000
    part = tmp_path / "huge.yaml"
    part.write_text(yaml.safe_dump(data))
    r = _arcloop("config", "check", str(part))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"path.segments: 100000000 is more than {MAX_SEGMENTS}" in r.stderr and str(part) in r.stderr
    data["path"]["segments"] = MAX_SEGMENTS          # the limit itself is a legal part
    part.write_text(yaml.safe_dump(data))
    assert _arcloop("config", "check", str(part)).returncode == 0


def test_a_million_line_job_is_refused_as_too_long_without_being_parsed():
    head = ["/JOB", "//NAME BIG", "//POS", "///NPOS 0,0,0,0,0,0", "//INST", "///DATE 2026/12/15 10:00",
            "///ATTR SC,RW", "///GROUP1 RB1", "NOP"]
    text = "\r\n".join(head + ["TIMER T=0.01"] * 1_000_000 + ["END"]) + "\r\n"
    r = check_text(text, "BIG.JBI")
    assert not r.ok and r.job is None
    (issue,) = r.issues
    assert issue.code == "too-long" and "1000010 lines" in issue.message and "not parsed" in issue.message
    # just over the per-job limit: parsed, and still too long (with the same count)
    cfg = ValidationConfig()
    text = "\r\n".join(head + ["TIMER T=0.01"] * cfg.max_lines + ["END"]) + "\r\n"
    r = check_text(text, "LONG.JBI", cfg)
    assert r.job is not None and any(i.code == "too-long" and f"{cfg.max_lines + 10} lines" in i.message
                                     for i in r.issues)


def test_fit_refuses_more_rows_than_its_limit_naming_the_file(tmp_path, monkeypatch):
    monkeypatch.setattr(fit_cmd, "MAX_ROWS", 10)
    csv = tmp_path / "pairs.csv"
    csv.write_text("speed,height\n" + "".join(f"{3 + i},{2.0 - 0.05 * i}\n" for i in range(11)))
    with pytest.raises(ConfigError, match=r"pairs\.csv: 11 rows, more than the 10 a fit takes"):
        fit_cmd.read_pairs(csv, None, None)
    csv.write_text("speed,height\n" + "".join(f"{3 + i},{2.0 - 0.05 * i}\n" for i in range(10)))
    assert len(fit_cmd.read_pairs(csv, None, None).v) == 10


@pytest.mark.parametrize("option, value, message", [
    ("--time-scale", "-1", "--time-scale: expected 0.1..1000"), ("--time-scale", "nan", "--time-scale: expected"),
    ("--fps", "0", "--fps: expected 1..1000"), ("--seed", "-3", "--seed: expected 0.."),
    ("--beta", "nan", "beta: expected a finite number"), ("--v-min", "17", "must be above v_min_mm_s = 17.0")])
def test_a_bad_build_option_is_one_line_and_exit_2_before_anything_starts(tmp_path, option, value, message):
    out = tmp_path / "b"
    extra = ["--v-max", "3"] if option == "--v-min" else []
    r = _arcloop("build", str(REPO / "config" / "parts" / "bent_tube_45.yaml"), option, value, *extra, "--layers", "2",
                 "--out", str(out), "--no-live")
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len([ln for ln in r.stderr.splitlines() if ln.strip()]) == 1, r.stderr
    assert not out.exists()                                      # nothing planned, nothing started


def test_bad_files_and_folders_are_one_line_errors(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\x7fELF\x02\x01\x01\x00\xff\xfe\x00")
    afile = tmp_path / "afile"
    afile.write_text("x")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "build.sqlite").write_bytes(b"not a database at all, just bytes" * 10)
    part = str(REPO / "config" / "parts" / "bent_tube_45.yaml")
    cases = [(("config", "check", str(empty)), "empty file, expected a YAML mapping"),
             (("config", "check", str(binary)), "line 1: not UTF-8 text"),
             (("build", part, "--config", str(empty), "--out", str(tmp_path / "b1"), "--no-live"), "empty file"),
             (("build", part, "--out", str(afile), "--no-live"), "is a file, expected a folder"),
             (("build", part, "--out", str(afile / "sub"), "--no-live"), "is a file, expected a folder"),
             (("report", str(corrupt)), "cannot open the build store (SQLite: file is not a database)")]
    for args, message in cases:
        r = _arcloop(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert message in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert len([ln for ln in r.stderr.splitlines() if ln.strip()]) == 1, (args, r.stderr)
    assert not (tmp_path / "b1").exists()


def test_the_daemon_does_not_start_on_an_empty_config(tmp_path):
    from arcloop.util.paths import daemon_executable

    empty = tmp_path / "empty.yaml"
    empty.write_text("\n")
    r = subprocess.run([str(daemon_executable()), "--config", str(empty)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "empty file, expected a YAML mapping" in r.stderr


def test_a_controller_that_is_not_a_dx200_is_a_recorded_pause_without_its_bytes(tmp_path):
    """An HTTP server where the controller should be: a one-line pause naming the controller, no traceback,
    none of its bytes on the terminal, nothing sent; the build folder resumes once the cell answers."""
    import http.server
    import threading

    from arcloop.loop.store import BuildStore
    from arcloop.util.netutil import free_tcp_port

    httpd = http.server.HTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        data = yaml.safe_load((REPO / "config" / "cell.yaml").read_text())
        data["controller"].update({"kind": "dx200", "command_port": httpd.server_port,
                                   "ftp_port": httpd.server_port, "timeout_s": 1.0})
        data["zenoh"] = {"mode": "peer", "listen": [], "connect": [f"tcp/127.0.0.1:{free_tcp_port()}"],
                         "multicast_scouting": False, "allow_plain": True}   # no daemon: the controller fails first
        data["urdf"] = str(REPO / "urdf" / "cell.urdf")
        cell = tmp_path / "cell.yaml"
        cell.write_text(yaml.safe_dump(data))
        out = tmp_path / "b"
        r = _arcloop("build", str(REPO / "config" / "parts" / "bent_tube_45.yaml"), "--cell", str(cell), "--layers",
                     "2", "--out", str(out), "--no-live")
    finally:
        httpd.shutdown()
    assert r.returncode == 3, r.stderr
    assert f"paused: the cell {cell} could not be opened" in r.stderr and "nothing was sent" in r.stderr
    assert "Traceback" not in r.stderr and "HTTP/" not in r.stderr and "<html" not in r.stderr.lower()
    with BuildStore.open(out / "build.sqlite", readonly=True) as store:
        assert any("could not be opened" in e["message"] for e in store.events("pause"))
        assert not store.events("job_sent")
