"""The SQLite build store: layer states in order, transactional steps, resume point, errors."""
from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from arcloop.loop.store import BuildStore, StoreError


def _plan(n_layers=3, n_seg=4):
    h_d = np.cumsum(np.full((n_layers, n_seg), 1.6), axis=0)
    return h_d, np.full((n_layers, n_seg), 1.6), np.full((n_layers, n_seg), 7.0), np.array([1, -1, 1][:n_layers])


def _run_layer(store, i, n_seg=4):
    store.write_job(i, np.full(n_seg, 1.6), np.full(n_seg, 7.0), {"status": "solved"}, f"L{i:03d}", "NOP\r\nEND\r\n")
    store.mark_started(i)
    store.mark_welded(i, twin_state=f"state{i}".encode())
    store.complete_layer(i, np.array([1.0, np.nan, 1.2, 1.3]), np.array([0.1, np.nan, 0.0, -0.1]),
                         np.array([5, 0, 6, 7]), np.array([0.01, np.nan, 0.02, 0.03]))


def test_layers_go_through_states_and_resume_point(tmp_path):
    p = tmp_path / "build.sqlite"
    store = BuildStore.create(p, {"part": "tube", "mode": "closed"})
    store.save_plan(*_plan())
    assert store.planned_layers() == 3 and store.first_incomplete_layer() == 0
    _run_layer(store, 0)
    store.write_job(1, np.ones(4), np.ones(4), {}, "L001", "x")
    store.mark_started(1)
    store.close()
    # A crash here: reopening sees layer 1 started (maybe welding), layer 0 complete.
    store = BuildStore.open(p)
    assert store.first_incomplete_layer() == 1
    assert store.layer(1).state == "started" and store.layer(1).attempts == 1
    h = store.heights(0)
    assert np.isnan(h["height_mm"][1]) and h["count"].tolist() == [5, 0, 6, 7]
    assert store.twin_state() == (0, b"state0")
    assert store.meta("mode") == "closed"
    assert store.meta("not_there", 7) == 7 and store.meta("not_there", None) is None
    with pytest.raises(KeyError):
        store.meta("not_there")
    np.testing.assert_allclose(store.plan_layer(2)["h_d"], np.full(4, 4.8))


def test_out_of_order_transitions_are_refused(tmp_path):
    store = BuildStore.create(tmp_path / "b.sqlite", {})
    store.save_plan(*_plan())
    with pytest.raises(StoreError, match="cannot go from 'planned' to 'started'"):
        store.mark_started(0)
    _run_layer(store, 0)
    with pytest.raises(StoreError, match="cannot go from 'complete'"):
        store.write_job(0, np.ones(4), np.ones(4), {}, "L000", "x")
    with pytest.raises(StoreError, match="cannot complete"):
        store.complete_layer(1, np.ones(4), np.ones(4), np.ones(4), np.ones(4))


def test_create_refuses_existing_and_open_refuses_foreign_files(tmp_path):
    p = tmp_path / "b.sqlite"
    BuildStore.create(p, {}).close()
    with pytest.raises(StoreError, match="exists already"):
        BuildStore.create(p, {})
    foreign = tmp_path / "other.sqlite"
    sqlite3.connect(foreign).execute("CREATE TABLE x (y)").connection.commit()
    with pytest.raises(StoreError, match="not an arcloop build store"):
        BuildStore.open(foreign)
    with pytest.raises(StoreError, match="no build store"):
        BuildStore.open(tmp_path / "missing.sqlite")


def test_a_failed_step_leaves_nothing_half_written(tmp_path):
    store = BuildStore.create(tmp_path / "b.sqlite", {})
    store.save_plan(*_plan())
    store.write_job(0, np.ones(4), np.ones(4), {}, "L000", "x")
    store.mark_started(0)
    store.mark_welded(0)
    with pytest.raises(Exception):
        # count cannot be converted: the whole step must roll back
        store.complete_layer(0, np.ones(4), np.ones(4), np.array([1, 2, "x", 4], dtype=object), np.ones(4))
    assert store.layer(0).state == "welded"
    assert store.heights(0)["count"].size == 0


def test_events_are_recorded_in_order(tmp_path):
    store = BuildStore.create(tmp_path / "b.sqlite", {})
    store.event("start", "build started")
    store.event("pause", "daemon gone", layer=3, data={"why": "liveliness"})
    ev = store.events()
    assert [e["kind"] for e in ev] == ["start", "pause"] and ev[1]["data"] == {"why": "liveliness"}
    assert store.events("pause")[0]["layer"] == 3


def test_measured_layers_are_the_per_layer_reads_in_two_queries(tmp_path):
    """What the control law reads before each layer: layers with speeds and heights, in order, below upto;
    a layer written but not measured (or only planned) is left out, as layer() and heights() say."""
    store = BuildStore.create(tmp_path / "build.sqlite", {"part": "tube"})
    store.save_plan(*_plan(3))
    _run_layer(store, 0)
    store.write_job(1, np.ones(4), np.array([6.0, 6.5, 7.0, 7.5]), {}, "L001", "x")   # speeds, no heights yet
    store.mark_started(1)
    got = store.measured_layers(3)
    assert [g[0] for g in got] == [0]
    j, v, h, e = got[0]
    rec, hts = store.layer(0), store.heights(0)
    np.testing.assert_array_equal(v, rec.v_cmd)
    np.testing.assert_array_equal(h, hts["height_mm"])   # NaN where the layer has none
    np.testing.assert_array_equal(e, hts["error_mm"])
    store.mark_welded(1)
    store.complete_layer(1, np.array([2.0, 2.1, np.nan, 2.3]), np.array([0.2, 0.1, np.nan, -0.2]),
                         np.array([3, 3, 0, 3]), np.full(4, 0.01))
    assert [g[0] for g in store.measured_layers(2)] == [0, 1]
    assert [g[0] for g in store.measured_layers(1)] == [0]     # below upto only
    np.testing.assert_array_equal(store.measured_layers(2)[1][1], [6.0, 6.5, 7.0, 7.5])
    # what it keeps follows the store's own writes: a shifted layer (the base-layer calibration)
    store.shift_heights(0, 0.5)
    np.testing.assert_array_equal(store.measured_layers(2)[0][2], store.heights(0)["height_mm"])
    assert store.measured_layers(2)[0][2][0] == pytest.approx(1.5)
    store.close()
