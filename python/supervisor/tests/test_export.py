"""`arcloop export DIR --format parquet|csv --out FILE`: the rows and columns against the build store read
independently with sqlite3 (one row per planned layer and segment), and the one-line errors."""
from __future__ import annotations

import csv
import io
import json
import math
import sqlite3
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from arcloop.loop.export import COLUMNS


def _export(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arcloop", "export", *args], capture_output=True, text=True,
                          timeout=60)


def _store_truth(db):
    """Independent reads: the row count from SQL, the heights table, the twin's last history rows."""
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        n_rows = c.execute("SELECT SUM(json_array_length(h_d)) FROM plan_layers").fetchone()[0]
        heights = {(l, k): (h, e, n, s) for l, k, h, e, n, s in
                   c.execute("SELECT layer, segment, height_mm, error_mm, count, spread_mm FROM heights")}
        v_cmd = {l: json.loads(v) for l, v in c.execute("SELECT layer, v_cmd FROM layers WHERE v_cmd IS NOT NULL")}
        states = c.execute("SELECT layer, state FROM twin_state").fetchall()
    truth = {}
    for layer, blob in states:
        with np.load(io.BytesIO(blob)) as z:
            truth[layer] = z["history"][-1]
    return n_rows, heights, v_cmd, truth


def _check(rows: list[dict], db) -> None:
    n_rows, heights, v_cmd, truth = _store_truth(db)
    assert len(rows) == n_rows == 150
    assert [r["layer"] for r in rows] == sorted(r["layer"] for r in rows)
    for r in rows:
        h, e, n, s = heights[(r["layer"], r["segment"])]
        if h is None:   # a segment with too few readings (a loaded host at time scale 100 drops frames)
            assert r["measured_height_mm"] is None and r["error_mm"] is None and r["missing"] is True
        else:
            assert math.isclose(r["measured_height_mm"], h, abs_tol=1e-12) and math.isclose(r["error_mm"], e, abs_tol=1e-12)
            assert r["missing"] is False
        assert r["reading_count"] == n
        assert math.isclose(r["commanded_speed_mm_s"], v_cmd[r["layer"]][r["segment"]], abs_tol=1e-12)
        assert math.isclose(r["true_height_mm"], truth[r["layer"]][r["segment"]], abs_tol=1e-12)
        if h is not None:
            assert math.isclose(r["measured_height_mm"] - r["desired_height_mm"], r["error_mm"], abs_tol=1e-9)


def test_parquet_export_matches_the_store(watched_build, tmp_path):
    out, *_ = watched_build
    dest = tmp_path / "b.parquet"
    r = _export(str(out), "--format", "parquet", "--out", str(dest))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"out": str(dest), "format": "parquet", "rows": 150, "layers": 3,
                                    "layers_with_true_height": 3}
    table = pq.read_table(dest)
    assert table.schema.names == [n for n, _ in COLUMNS]
    assert str(table.schema.field("missing").type) == "bool" and str(table.schema.field("layer").type) == "int32"
    _check(table.to_pylist(), out / "build.sqlite")


def test_csv_export_matches_the_store(watched_build, tmp_path):
    out, *_ = watched_build
    dest = tmp_path / "b.csv"
    r = _export(str(out), "--format", "csv", "--out", str(dest))
    assert r.returncode == 0, r.stderr
    with open(dest, newline="") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == [n for n, _ in COLUMNS]
        types = dict(COLUMNS)
        conv = {"int32": int, "int8": int, "float64": float, "string": str, "bool": lambda s: s == "true"}
        rows = [{k: (None if v == "" else conv[types[k]](v)) for k, v in row.items()} for row in reader]
    _check(rows, out / "build.sqlite")


def test_export_does_not_write_the_store(watched_build, tmp_path):
    out, *_ = watched_build
    before = (out / "build.sqlite").stat().st_mtime_ns
    assert _export(str(out), "--format", "csv", "--out", str(tmp_path / "x.csv")).returncode == 0
    assert (out / "build.sqlite").stat().st_mtime_ns == before


@pytest.mark.parametrize("case", ["missing_dir", "not_a_build", "out_is_dir", "out_parent_missing"])
def test_export_errors_are_one_line(case, watched_build, tmp_path):
    out, *_ = watched_build
    d, dest = str(out), str(tmp_path / "x.parquet")
    expected = {"missing_dir": f"{tmp_path / 'nope'}: no such folder",
                "not_a_build": f"{tmp_path}: not a build folder (no build.sqlite)",
                "out_is_dir": f"--out {tmp_path}: is a folder, expected a file name",
                "out_parent_missing": f"--out {tmp_path / 'no' / 'x.csv'}: the folder {tmp_path / 'no'} does not exist"}
    if case == "missing_dir":
        d = str(tmp_path / "nope")
    elif case == "not_a_build":
        d = str(tmp_path)
    elif case == "out_is_dir":
        dest = str(tmp_path)
    else:
        dest = str(tmp_path / "no" / "x.csv")
    r = _export(d, "--out", dest)
    assert r.returncode == 2
    assert r.stderr.splitlines() == [f"arcloop export: error: {expected[case]}"]
    assert r.stdout == ""


def test_export_refuses_an_unwritable_folder(watched_build, tmp_path):
    import os

    if os.geteuid() == 0:
        # root writes anywhere: an unwritable destination is one that cannot be created (a file as folder)
        blocker = tmp_path / "file"
        blocker.write_text("x")
        dest = blocker / "x.csv"
        msg = f"--out {dest}: {blocker} is a file, not a folder"
    else:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        dest = ro / "x.csv"
        msg = f"--out {dest}: the folder {ro} is not writable"
    out, *_ = watched_build
    r = _export(str(out), "--out", str(dest))
    assert r.returncode == 2 and r.stderr.splitlines() == [f"arcloop export: error: {msg}"]
