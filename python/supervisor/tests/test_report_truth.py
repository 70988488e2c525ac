"""The report's true figures on a twin build: the plant's surface saved after each layer against the plan,
next to the measured ones; none on a real cell; a dry-run layer has none. Real SQLite store, real plant
states (the npz the twin saves), figures checked against numbers computed here from the plant itself."""
from __future__ import annotations

import json

import numpy as np
import pytest

from arcloop.loop.report import write_report
from arcloop.loop.store import BuildStore
from arcloop.twin.plant import Plant, PlantParams

N_SEG = 8


def _store(tmp_path, n_layers: int) -> tuple[BuildStore, np.ndarray]:
    h_d = np.cumsum(np.full((n_layers, N_SEG), 1.6), axis=0)
    store = BuildStore.create(tmp_path / "build.sqlite", {"mode": "closed", "model_name": "hot"})
    store.save_plan(h_d, np.full((n_layers, N_SEG), 1.6), np.full((n_layers, N_SEG), 7.0),
                    np.array([1 if i % 2 == 0 else -1 for i in range(n_layers)]))
    return store, h_d


def _weld(store: BuildStore, i: int, state: bytes | None, measured: np.ndarray, h_d: np.ndarray) -> None:
    store.write_job(i, np.full(N_SEG, 1.6), np.full(N_SEG, 7.0), {}, f"L{i:03d}", "NOP\r\nEND\r\n")
    store.mark_started(i)
    if state is None:
        store.mark_dry(i)
    else:
        store.mark_welded(i, state)
    store.complete_layer(i, measured, measured - h_d[i], np.ones(N_SEG, int), np.zeros(N_SEG))


def test_twin_report_carries_the_true_figures_next_to_the_measured(tmp_path):
    store, h_d = _store(tmp_path, 4)
    plant = Plant(PlantParams(), N_SEG, 4.0, seed=3)
    rows = []
    for i in range(4):
        plant.deposit_layer(np.full(N_SEG, 7.0), 1 if i % 2 == 0 else -1)
        path = tmp_path / f"s{i}.npz"
        plant.save(path)
        measured = plant.measure()
        measured[2] = np.nan                        # a segment the camera missed: the truth still has it
        rows.append(plant.segment_heights())
        _weld(store, i, path.read_bytes(), measured, h_d)
    store.close()
    rep = write_report(tmp_path, plots=True)
    truth = np.array(rows) - h_d
    want = np.sqrt(np.mean(truth ** 2, axis=1))
    got = [entry["true_rmse_mm"] for entry in rep["layers"]]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert [entry["true_max_abs_error_mm"] for entry in rep["layers"]] == pytest.approx(np.max(np.abs(truth), 1))
    assert rep["true_final_rmse_mm"] == pytest.approx(want[-1], rel=1e-12)
    assert rep["true_max_rmse_mm"] == pytest.approx(want.max(), rel=1e-12)
    # the measured figures are a different number (the measurement noise), from 7 of 8 segments
    assert all(entry["measured_segments"] == 7 for entry in rep["layers"])
    assert rep["final_rmse_mm"] != pytest.approx(rep["true_final_rmse_mm"], rel=1e-6)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["true_final_rmse_mm"] == rep["true_final_rmse_mm"]
    assert "rmse_per_layer.png" in rep["plots"] and (tmp_path / "shape.png").stat().st_size > 5000


def test_a_real_cell_or_dry_run_layer_has_no_true_figures(tmp_path):
    store, h_d = _store(tmp_path, 3)
    plant = Plant(PlantParams(), N_SEG, 4.0, seed=1)
    plant.deposit_layer(np.full(N_SEG, 7.0), 1)
    plant.save(tmp_path / "s0.npz")
    _weld(store, 0, (tmp_path / "s0.npz").read_bytes(), h_d[0] + 0.1, h_d)
    _weld(store, 1, None, h_d[1] + 0.2, h_d)                      # dry run: no state saved
    _weld(store, 2, b"not an npz", h_d[2] + 0.3, h_d)              # unreadable state: skipped, not fatal
    store.close()
    rep = write_report(tmp_path, plots=False)
    assert [entry["true_rmse_mm"] is None for entry in rep["layers"]] == [False, True, True]
    assert rep["true_final_rmse_mm"] == rep["true_max_rmse_mm"] == pytest.approx(
        float(np.sqrt(np.mean((plant.segment_heights() - h_d[0]) ** 2))), rel=1e-12)
    assert rep["final_rmse_mm"] == pytest.approx(0.3)


def test_no_twin_states_no_true_figures(tmp_path):
    store, h_d = _store(tmp_path, 2)
    for i in range(2):
        _weld(store, i, None, h_d[i] + 0.1, h_d)
    store.close()
    rep = write_report(tmp_path, plots=True)
    assert rep["true_final_rmse_mm"] is None and rep["true_max_rmse_mm"] is None
    assert rep["final_rmse_mm"] == pytest.approx(0.1)
