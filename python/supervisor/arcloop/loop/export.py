"""A build's per-segment table (``arcloop export``): one row per planned layer and segment.

Read from the build store only, read-only (a SQLite ``mode=ro`` connection: exporting a running or a
crashed build changes nothing in it). Columns, in order (``COLUMNS``; units in the names):

    layer, segment, layer_state, direction, desired_height_mm, measured_height_mm, error_mm,
    commanded_speed_mm_s, target_increment_mm, reading_count, spread_mm, missing, true_height_mm

Null where the store has no value: the measured columns of a layer that is not complete, the
commanded speed and target of a layer whose job was not written, ``missing`` of a layer without
heights (else true when the layer is complete and its segment has no height), ``true_height_mm``
unless the twin's part state after that layer is in the store (the twin's own per-segment surface
height after the layer, in the same flattened frame as the measured heights). The file is written
atomically (arcloop.util.atomic): it is whole or absent.
"""
from __future__ import annotations

import csv
import io
import json
import math
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from arcloop.loop.store import connect_readonly
from arcloop.util.atomic import write_bytes

#: (name, arrow type name) of every column, in order
COLUMNS: tuple[tuple[str, str], ...] = (
    ("layer", "int32"), ("segment", "int32"), ("layer_state", "string"), ("direction", "int8"),
    ("desired_height_mm", "float64"), ("measured_height_mm", "float64"), ("error_mm", "float64"),
    ("commanded_speed_mm_s", "float64"), ("target_increment_mm", "float64"), ("reading_count", "int32"),
    ("spread_mm", "float64"), ("missing", "bool"), ("true_height_mm", "float64"),
)
FORMATS = ("parquet", "csv")


class ExportError(RuntimeError):
    """A build folder that cannot be exported, or a destination that cannot be written (one line)."""


@dataclass
class ExportResult:
    path: Path
    rows: int
    layers: int
    with_true_height: int   #: layers with the twin's true heights


def _connect_ro(build_dir: Path) -> sqlite3.Connection:
    if not build_dir.exists():
        raise ExportError(f"{build_dir}: no such folder")
    if not build_dir.is_dir():
        raise ExportError(f"{build_dir}: not a folder (expected a build folder holding build.sqlite)")
    db = build_dir / "build.sqlite"
    if not db.is_file():
        raise ExportError(f"{build_dir}: not a build folder (no build.sqlite)")
    try:
        conn = connect_readonly(db)
        conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        conn.execute("SELECT layer FROM plan_layers LIMIT 1").fetchone()
    except sqlite3.DatabaseError as e:
        raise ExportError(f"{db}: not an arcloop build store ({e})") from None
    return conn


def _floats(text: str | None) -> list[float | None] | None:
    return None if text is None else [None if v is None else float(v) for v in json.loads(text)]


def _true_heights(state: bytes) -> list[float] | None:
    """The twin's per-segment surface after the layer: the last row of the plant's history."""
    try:
        with np.load(io.BytesIO(state), allow_pickle=False) as z:
            hist = np.asarray(z["history"], float)
    except Exception:   # an unreadable state leaves the column null rather than failing the export
        return None
    return [float(x) for x in hist[-1]] if hist.ndim == 2 and hist.shape[0] else None


def build_rows(build_dir: str | Path) -> tuple[dict[str, list[Any]], int]:
    """The table as columns (name -> values, None = null) and the number of layers with true heights."""
    conn = _connect_ro(Path(build_dir))
    try:
        plan = conn.execute("SELECT layer, direction, h_d FROM plan_layers ORDER BY layer").fetchall()
        layers = {r[0]: r[1:] for r in conn.execute("SELECT layer, state, dh_target, v_cmd FROM layers")}
        heights: dict[tuple[int, int], tuple] = {
            (r[0], r[1]): r[2:] for r in conn.execute(
                "SELECT layer, segment, height_mm, error_mm, count, spread_mm FROM heights")}
        truth = {}
        for layer, state in conn.execute("SELECT layer, state FROM twin_state"):
            t = _true_heights(bytes(state))
            if t is not None:
                truth[layer] = t
    except sqlite3.DatabaseError as e:
        raise ExportError(f"{Path(build_dir) / 'build.sqlite'}: cannot read ({e})") from None
    finally:
        conn.close()
    cols: dict[str, list[Any]] = {name: [] for name, _ in COLUMNS}
    for layer, direction, h_d_text in plan:
        h_d = _floats(h_d_text) or []
        state, dh_text, v_text = layers.get(layer, (None, None, None))
        dh, v = _floats(dh_text), _floats(v_text)
        has_heights = any((layer, k) in heights for k in range(len(h_d)))
        t = truth.get(layer)
        for k, hd in enumerate(h_d):
            hrow = heights.get((layer, k))
            measured = hrow[0] if hrow else None
            cols["layer"].append(layer)
            cols["segment"].append(k)
            cols["layer_state"].append(state)
            cols["direction"].append(direction)
            cols["desired_height_mm"].append(hd)
            cols["measured_height_mm"].append(measured)
            cols["error_mm"].append(hrow[1] if hrow else None)
            cols["commanded_speed_mm_s"].append(v[k] if v is not None and k < len(v) else None)
            cols["target_increment_mm"].append(dh[k] if dh is not None and k < len(dh) else None)
            cols["reading_count"].append(hrow[2] if hrow else None)
            cols["spread_mm"].append(hrow[3] if hrow else None)
            cols["missing"].append((measured is None) if has_heights and state == "complete" else None)
            cols["true_height_mm"].append(t[k] if t is not None and k < len(t) else None)
    return cols, len(truth)


def _csv_bytes(cols: dict[str, list[Any]]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = [n for n, _ in COLUMNS]
    w.writerow(names)

    def cell(v: Any) -> str:
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return ""          # null: an empty field
        if isinstance(v, bool):
            return "true" if v else "false"
        return repr(v) if isinstance(v, float) else str(v)
    for row in zip(*(cols[n] for n in names)):
        w.writerow([cell(v) for v in row])
    return buf.getvalue().encode("utf-8")


def _parquet_bytes(cols: dict[str, list[Any]], meta: dict[str, str]) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {"int8": pa.int8(), "int32": pa.int32(), "float64": pa.float64(), "bool": pa.bool_(),
             "string": pa.string()}
    schema = pa.schema([pa.field(n, types[t]) for n, t in COLUMNS], metadata=meta)
    table = pa.table({n: pa.array(cols[n], type=types[t]) for n, t in COLUMNS}, schema=schema)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    return sink.getvalue().to_pybytes()


def check_destination(out: Path) -> None:
    """Refuses, before any work, a destination that is a folder or whose folder cannot be written."""
    if out.is_dir():
        raise ExportError(f"--out {out}: is a folder, expected a file name")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.exists():
        raise ExportError(f"--out {out}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise ExportError(f"--out {out}: {parent} is a file, not a folder")
    import os

    if not os.access(parent, os.W_OK | os.X_OK):
        raise ExportError(f"--out {out}: the folder {parent} is not writable")


def export(build_dir: str | Path, out: str | Path, fmt: str) -> ExportResult:
    """Writes the table of ``build_dir`` to ``out`` as ``fmt`` (parquet or csv), atomically."""
    if fmt not in FORMATS:
        raise ExportError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    out = Path(out)
    check_destination(out)
    cols, with_truth = build_rows(build_dir)
    data = (_csv_bytes(cols) if fmt == "csv"
            else _parquet_bytes(cols, {"arcloop.source": str(Path(build_dir).resolve() / "build.sqlite")}))
    try:
        write_bytes(out, data)
    except OSError as e:
        raise ExportError(f"--out {out}: cannot write: {e.strerror or e}") from None
    return ExportResult(out, len(cols["layer"]), len(set(cols["layer"])), with_truth)
