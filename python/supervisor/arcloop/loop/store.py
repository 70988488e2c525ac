"""The build store: one SQLite file per build (``DIR/build.sqlite``).

Everything a build does is recorded here as it happens, each step in its own
transaction, so a crash loses at most the step in flight and ``arcloop build --resume``
knows exactly where to go on. A layer moves through these states, in order:

    planned -> job_written -> started -> welded -> complete
                           started -> aborted -> job_written   (a re-weld)
                           started -> dry -> complete          (a dry run: arc off)

``started``: the job was started on the controller (metal may be going down);
``welded``: the job was verified to run from START to its END (the layer is on the part, with the
twin's part state saved); ``aborted``: the job did not (alarm, hold, stop, fault): part of the layer
may be on the part, the reason is the layer's ``layer_aborted`` event; ``dry``: a dry-run job ran
with the arc off (nothing was welded); ``complete``: its heights are recorded. Resume goes on at
the first layer that is not complete; a layer that reached ``welded`` is never welded again.
"""
from __future__ import annotations

import json
import logging
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np

STATES = ("planned", "job_written", "started", "welded", "aborted", "dry", "complete")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS plan_layers (
  layer INTEGER PRIMARY KEY, direction INTEGER NOT NULL,
  h_d TEXT NOT NULL, dh_nom TEXT NOT NULL, v_nom TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS layers (
  layer INTEGER PRIMARY KEY, state TEXT NOT NULL,
  dh_target TEXT, v_cmd TEXT, solver TEXT, job_name TEXT, job_text TEXT,
  written_at REAL, started_at REAL, welded_at REAL, completed_at REAL,
  attempts INTEGER NOT NULL DEFAULT 0);
CREATE TABLE IF NOT EXISTS heights (
  layer INTEGER NOT NULL, segment INTEGER NOT NULL,
  height_mm REAL, error_mm REAL, count INTEGER NOT NULL, spread_mm REAL,
  PRIMARY KEY (layer, segment));
CREATE TABLE IF NOT EXISTS events (
  id INTEGER PRIMARY KEY AUTOINCREMENT, t REAL NOT NULL, layer INTEGER,
  kind TEXT NOT NULL, message TEXT NOT NULL, data TEXT);
CREATE TABLE IF NOT EXISTS twin_state (layer INTEGER PRIMARY KEY, state BLOB NOT NULL);
"""


_REQUIRED = object()


class StoreError(RuntimeError):
    pass


def _floats(values: Iterable[Any]) -> np.ndarray:
    """float64 of stored values, NaN for a NULL (SQLite) or null (JSON)."""
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _arr(text: str | None) -> np.ndarray | None:
    return None if text is None else _floats(json.loads(text))


def _json_list(a: Any) -> str:
    return json.dumps([None if (v is None or not np.isfinite(v)) else float(v) for v in np.asarray(a, float)])


@dataclass
class LayerRecord:
    layer: int
    state: str
    dh_target: np.ndarray | None
    v_cmd: np.ndarray | None
    solver: dict | None
    job_name: str | None
    job_text: str | None
    attempts: int
    started_at: float | None
    completed_at: float | None


def connect_readonly(path: str | Path) -> sqlite3.Connection:
    """A connection to the store at ``path`` that cannot write it (reports, exports). ``mode=ro`` first;
    on read-only media a WAL database cannot make its -shm file, so it is then opened as immutable
    (nothing may write it meanwhile: a build on read-only media is finished). The URI from as_uri keeps a
    folder name with '?', '#' or spaces one path."""
    uri = Path(path).resolve().as_uri()
    try:
        conn = sqlite3.connect(f"{uri}?mode=ro", uri=True, isolation_level=None, timeout=10.0)
        conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
        return conn
    except sqlite3.OperationalError:
        return sqlite3.connect(f"{uri}?immutable=1", uri=True, isolation_level=None)


class BuildStore:
    """A build's SQLite file. Open with ``BuildStore.create`` or ``BuildStore.open``."""

    def __init__(self, path: str | Path, conn: sqlite3.Connection) -> None:
        self.path = Path(path)
        self._db = conn
        #: called with (kind, message, layer) after each event is committed (the live view's hook); an
        #: error in it is logged, never raised: the event is recorded either way
        self.on_event: Callable[[str, str, int | None], None] | None = None
        #: measured_layers' rows already read (layer -> (v_cmd, height_mm, error_mm)); a write of a layer's
        #: speeds or heights through this store drops its row (one build writes its store through one object)
        self._measured: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    # ---- lifecycle ---------------------------------------------------------------
    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), isolation_level=None, timeout=10.0)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")  # a committed step survives a power cut
        conn.execute("PRAGMA foreign_keys=ON")
        return conn

    @classmethod
    def create(cls, path: str | Path, meta: dict[str, Any]) -> "BuildStore":
        p = Path(path)
        if p.exists():
            raise StoreError(f"{p}: a build store exists already (use --resume to continue it)")
        p.parent.mkdir(parents=True, exist_ok=True)
        return cls(p, cls._connect(p))._initialise(meta)

    @classmethod
    def in_memory(cls, meta: dict[str, Any]) -> "BuildStore":
        """A store that lives in memory only (in-process experiments: nothing to resume)."""
        return cls(":memory:", sqlite3.connect(":memory:", isolation_level=None))._initialise(meta)

    def _initialise(self, meta: dict[str, Any]) -> "BuildStore":
        self._db.executescript(_SCHEMA)
        with self._tx() as db:
            for k, v in {**meta, "created_at": time.time(), "schema_version": 1}.items():
                db.execute("INSERT INTO meta VALUES (?, ?)", (k, json.dumps(v)))
        return self

    @classmethod
    def open(cls, path: str | Path, readonly: bool = False) -> "BuildStore":
        """The store at ``path``; ``readonly``: a connection that cannot write (reports, exports)."""
        p = Path(path)
        if not p.is_file():
            raise StoreError(f"{p}: no build store here")
        try:
            store = cls(p, connect_readonly(p) if readonly else cls._connect(p))
        except sqlite3.DatabaseError as e:   # not SQLite at all, or a read-only folder for the WAL
            raise StoreError(f"{p}: cannot open the build store (SQLite: {e})") from None
        try:
            store.meta("schema_version")
        except (sqlite3.DatabaseError, KeyError) as e:
            store.close()
            raise StoreError(f"{p}: not an arcloop build store ({e})") from None
        return store

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> "BuildStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    class _Tx:
        def __init__(self, db: sqlite3.Connection) -> None:
            self.db = db

        def __enter__(self) -> sqlite3.Connection:
            self.db.execute("BEGIN IMMEDIATE")
            return self.db

        def __exit__(self, exc_type, *rest) -> None:
            self.db.execute("ROLLBACK" if exc_type else "COMMIT")

    def _tx(self) -> "_Tx":
        return BuildStore._Tx(self._db)

    # ---- meta and plan -----------------------------------------------------------
    def meta(self, key: str, default: Any = _REQUIRED) -> Any:
        """A meta value; KeyError when absent unless a default is given."""
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if row is None:
            if default is _REQUIRED:
                raise KeyError(key)
            return default
        return json.loads(row[0])

    def set_meta(self, key: str, value: Any) -> None:
        with self._tx() as db:
            db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def save_plan(self, h_d: np.ndarray, dh_nom: np.ndarray, v_nom: np.ndarray, directions: np.ndarray) -> None:
        """The planned layers (layer 0 = the first deposited layer after the base)."""
        with self._tx() as db:
            for i in range(h_d.shape[0]):
                db.execute("INSERT OR REPLACE INTO plan_layers VALUES (?, ?, ?, ?, ?)",
                           (i, int(directions[i]), _json_list(h_d[i]), _json_list(dh_nom[i]), _json_list(v_nom[i])))
                db.execute("INSERT OR IGNORE INTO layers (layer, state) VALUES (?, 'planned')", (i,))
            db.execute("INSERT OR REPLACE INTO meta VALUES ('planned_layers', ?)", (json.dumps(int(h_d.shape[0])),))

    def plan_layer(self, layer: int) -> dict[str, Any]:
        row = self._db.execute("SELECT direction, h_d, dh_nom, v_nom FROM plan_layers WHERE layer = ?",
                               (layer,)).fetchone()
        if row is None:
            raise KeyError(f"layer {layer} is not planned")
        return {"direction": row[0], "h_d": _arr(row[1]), "dh_nom": _arr(row[2]), "v_nom": _arr(row[3])}

    def planned_layers(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM plan_layers").fetchone()[0])

    # ---- layer progress ----------------------------------------------------------
    def _advance(self, layer: int, to: str, allowed_from: tuple[str, ...], **cols: Any) -> None:
        with self._tx() as db:
            row = db.execute("SELECT state FROM layers WHERE layer = ?", (layer,)).fetchone()
            if row is None:
                raise StoreError(f"layer {layer} is not planned")
            if row[0] not in allowed_from:
                raise StoreError(f"layer {layer}: cannot go from '{row[0]}' to '{to}'")
            sets = ", ".join(f"{k} = ?" for k in cols)
            db.execute(f"UPDATE layers SET state = ?{', ' + sets if sets else ''} WHERE layer = ?",
                       (to, *cols.values(), layer))

    def write_job(self, layer: int, dh_target: np.ndarray, v_cmd: np.ndarray, solver: dict, job_name: str,
                  job_text: str) -> None:
        """The layer's commanded speeds and its validated job, before anything is sent."""
        self._measured.pop(layer, None)
        self._advance(layer, "job_written", ("planned", "job_written", "started", "aborted"),
                      dh_target=_json_list(dh_target), v_cmd=_json_list(v_cmd), solver=json.dumps(solver),
                      job_name=job_name, job_text=job_text, written_at=time.time())

    def mark_started(self, layer: int) -> None:
        with self._tx() as db:
            db.execute("UPDATE layers SET attempts = attempts + 1 WHERE layer = ?", (layer,))
        self._advance(layer, "started", ("job_written",), started_at=time.time())

    def mark_welded(self, layer: int, twin_state: bytes | None = None) -> None:
        """The job was verified to end at its END line: the layer is on the part (with the twin's part state)."""
        self._end_job(layer, "welded", twin_state)

    def mark_dry(self, layer: int) -> None:
        """A dry-run job (arc off) was verified to run to its END: nothing was welded."""
        self._end_job(layer, "dry", None)

    def mark_aborted(self, layer: int, reason: str, twin_state: bytes | None = None) -> None:
        """The started job did not run to its END: part of the layer may be on the part."""
        self._end_job(layer, "aborted", twin_state)
        self.event("layer_aborted", reason, layer=layer)

    def _end_job(self, layer: int, to: str, twin_state: bytes | None) -> None:
        with self._tx() as db:
            row = db.execute("SELECT state FROM layers WHERE layer = ?", (layer,)).fetchone()
            if row is None or row[0] != "started":
                raise StoreError(f"layer {layer}: cannot go from '{row[0] if row else None}' to '{to}'")
            db.execute("UPDATE layers SET state = ?, welded_at = ? WHERE layer = ?", (to, time.time(), layer))
            if twin_state is not None:
                db.execute("INSERT OR REPLACE INTO twin_state VALUES (?, ?)", (layer, twin_state))

    def abort_reason(self, layer: int) -> str | None:
        """Why the layer's last job was aborted (its newest ``layer_aborted`` event), or None."""
        row = self._db.execute("SELECT message FROM events WHERE kind = 'layer_aborted' AND layer = ? "
                               "ORDER BY id DESC LIMIT 1", (layer,)).fetchone()
        return row[0] if row else None

    def complete_layer(self, layer: int, height_mm: np.ndarray, error_mm: np.ndarray, count: np.ndarray,
                       spread_mm: np.ndarray) -> None:
        """The layer's measured heights (NaN = missing) and errors; the layer is done."""
        self._measured.pop(layer, None)
        with self._tx() as db:
            row = db.execute("SELECT state FROM layers WHERE layer = ?", (layer,)).fetchone()
            if row is None or row[0] not in ("welded", "dry"):
                raise StoreError(f"layer {layer}: cannot complete from '{row[0] if row else None}'")
            for k in range(len(height_mm)):
                vals = [None if not np.isfinite(x) else float(x) for x in (height_mm[k], error_mm[k], spread_mm[k])]
                db.execute("INSERT OR REPLACE INTO heights VALUES (?, ?, ?, ?, ?, ?)",
                           (layer, k, vals[0], vals[1], int(count[k]), vals[2]))
            db.execute("UPDATE layers SET state = 'complete', completed_at = ? WHERE layer = ?", (time.time(), layer))

    def shift_heights(self, layer: int, delta_mm: float) -> None:
        """Adds delta to a completed layer's heights and errors (the base-layer offset calibration)."""
        self._measured.pop(layer, None)
        with self._tx() as db:
            db.execute("UPDATE heights SET height_mm = height_mm + ?, error_mm = error_mm + ? WHERE layer = ?",
                       (delta_mm, delta_mm, layer))

    def layer(self, layer: int) -> LayerRecord:
        row = self._db.execute(
            "SELECT layer, state, dh_target, v_cmd, solver, job_name, job_text, attempts, started_at, completed_at "
            "FROM layers WHERE layer = ?", (layer,)).fetchone()
        if row is None:
            raise KeyError(f"layer {layer} is not planned")
        return LayerRecord(row[0], row[1], _arr(row[2]), _arr(row[3]), json.loads(row[4]) if row[4] else None,
                           row[5], row[6], row[7], row[8], row[9])

    def layers(self) -> Iterator[LayerRecord]:
        for (i,) in self._db.execute("SELECT layer FROM layers ORDER BY layer").fetchall():
            yield self.layer(i)

    def first_incomplete_layer(self) -> int | None:
        row = self._db.execute("SELECT MIN(layer) FROM layers WHERE state != 'complete'").fetchone()
        return row[0]

    def heights(self, layer: int) -> dict[str, np.ndarray]:
        rows = self._db.execute("SELECT segment, height_mm, error_mm, count, spread_mm FROM heights "
                                "WHERE layer = ? ORDER BY segment", (layer,)).fetchall()
        return {"height_mm": _floats(r[1] for r in rows), "error_mm": _floats(r[2] for r in rows),
                "count": np.array([r[3] for r in rows], dtype=int), "spread_mm": _floats(r[4] for r in rows)}

    def measured_layers(self, upto: int) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """(layer, v_cmd, height_mm, error_mm) of layers 0..upto-1 that have commanded speeds and heights, in
        layer order: what :meth:`layer` and :meth:`heights` give per layer. The control law reads every
        earlier layer before each layer: the rows read once are kept (dropped again when this store writes
        that layer), so each call reads only the layers it has not seen (all of them were read per layer
        before, ~20 ms a layer at the end of the 107-layer demo)."""
        known = self._measured
        missing = [j for j in range(upto) if j not in known]
        if missing:
            lo = missing[0]
            speeds = {j: _arr(t) for j, t in self._db.execute(
                "SELECT layer, v_cmd FROM layers WHERE layer >= ? AND layer < ? AND v_cmd IS NOT NULL", (lo, upto))
                if j not in known}
            rows: dict[int, list[tuple[Any, Any]]] = {}
            for j, h, e in self._db.execute("SELECT layer, height_mm, error_mm FROM heights WHERE layer >= ? AND "
                                            "layer < ? ORDER BY layer, segment", (lo, upto)):
                if j in speeds:
                    rows.setdefault(j, []).append((h, e))
            for j, v in speeds.items():
                r = rows.get(j)
                if r:   # a layer without heights yet is read again next time
                    known[j] = (v, _floats(x[0] for x in r), _floats(x[1] for x in r))
        return [(j, *known[j]) for j in range(upto) if j in known]

    def twin_state(self) -> tuple[int, bytes] | None:
        """The twin part's state after the last welded layer (for resume)."""
        row = self._db.execute("SELECT layer, state FROM twin_state ORDER BY layer DESC LIMIT 1").fetchone()
        return (row[0], bytes(row[1])) if row else None

    def twin_states(self) -> Iterator[tuple[int, bytes]]:
        """(layer, the twin part's state saved after that layer was welded), in layer order (twin builds)."""
        for layer, state in self._db.execute("SELECT layer, state FROM twin_state ORDER BY layer").fetchall():
            yield int(layer), bytes(state)

    # ---- events ------------------------------------------------------------------
    def event(self, kind: str, message: str, layer: int | None = None, data: Any = None) -> None:
        with self._tx() as db:
            db.execute("INSERT INTO events (t, layer, kind, message, data) VALUES (?, ?, ?, ?, ?)",
                       (time.time(), layer, kind, message, json.dumps(data) if data is not None else None))
        if self.on_event is not None:
            try:
                self.on_event(kind, message, layer)
            except Exception as e:  # an observer never costs the build a step
                logging.getLogger("arcloop.store").warning("event observer failed: %s", e)

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        q = "SELECT t, layer, kind, message, data FROM events"
        args: tuple = ()
        if kind:
            q += " WHERE kind = ?"
            args = (kind,)
        return [{"t": r[0], "layer": r[1], "kind": r[2], "message": r[3], "data": json.loads(r[4]) if r[4] else None}
                for r in self._db.execute(q + " ORDER BY id", args).fetchall()]
