"""The measurement statistics of a twin build: measured heights minus the plant's true surface, per layer.

The same decomposition as the plant's stand-in noise model (:class:`arcloop.twin.plant.MeasurementNoise`,
fitted to the real builds), so the two can be put side by side (docs/twin.md, "The camera chain"):

- ``offset_mean_mm``: the mean error left after the base layer's height-offset calibration;
- ``layer_sigma_mm``: the spread over layers of each layer's mean error (interior segments);
- ``lag_mm``: the height read for a segment is the surface ``lag_mm`` behind the torch along the travel
  direction, e ~ -lag * direction * dH/ds (least squares on the true surface's slope along the path);
- ``smooth_sigma_mm`` / ``white_sigma_mm``: the rest, split by its lag-1 correlation along the path
  (correlation length one segment, as the calibration does);
- ``start_bias_mm`` / ``stop_bias_mm``: the layer's first / last segment (travel order) against the
  layer's interior median.

Layers are those with a true surface and a measurement, after the base layer (``first_layer``).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np


@dataclass
class MeasurementStats:
    layers: int
    offset_mean_mm: float
    layer_sigma_mm: float
    smooth_sigma_mm: float
    white_sigma_mm: float
    start_bias_mm: float
    stop_bias_mm: float
    lag_mm: float
    rms_mm: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def measurement_statistics(measured: np.ndarray, true: np.ndarray, directions: np.ndarray,
                           segment_length_mm: np.ndarray) -> MeasurementStats:
    """``measured``, ``true``: (layers, segments) in path order (NaN: missing); ``directions``: +1 / -1 per
    layer; ``segment_length_mm``: (segments,). The path is closed (the bent tube's)."""
    m = np.asarray(measured, float)
    h = np.asarray(true, float)
    d = np.asarray(directions, int)
    L, n = m.shape
    e = m - h
    ds = np.asarray(segment_length_mm, float)
    # the true surface's slope along the path (central differences, closed path)
    span = 0.5 * np.roll(ds, 1) + ds + 0.5 * np.roll(ds, -1)      # centre of k-1 to centre of k+1
    slope = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) / span[None, :]
    first = np.where(d == 1, 0, n - 1)
    last = np.where(d == 1, n - 1, 0)
    interior = np.ones((L, n), bool)
    interior[np.arange(L), first] = False
    interior[np.arange(L), last] = False
    ok = interior & np.isfinite(e)
    x = -d[:, None] * slope
    xs, es = x[ok], e[ok]
    layer_mean = np.array([np.nanmean(np.where(ok[i], e[i], np.nan)) if ok[i].any() else np.nan for i in range(L)])
    # lag against the slope, with each layer's mean taken out
    ec = es - np.repeat(layer_mean, ok.sum(axis=1))
    xc = xs - np.repeat(np.array([x[i][ok[i]].mean() if ok[i].any() else 0.0 for i in range(L)]), ok.sum(axis=1))
    lag = float(np.dot(xc, ec) / np.dot(xc, xc)) if np.dot(xc, xc) > 0 else 0.0
    res = np.where(ok, e - layer_mean[:, None] - lag * (x - np.nanmean(np.where(ok, x, np.nan), axis=1)[:, None]),
                   np.nan)
    var = float(np.nanmean(res * res))
    # the plant's model: an AR(1) part of correlation exp(-1) at one segment plus white noise, so the
    # lag-1 covariance is exp(-1) var_s
    cov1 = float(np.nanmean(res[:, 1:] * res[:, :-1]))
    var_s = min(var, max(cov1, 0.0) / math.exp(-1.0))
    med = np.array([np.nanmedian(np.where(ok[i], e[i], np.nan)) if ok[i].any() else np.nan for i in range(L)])
    start = e[np.arange(L), first] - med
    stop = e[np.arange(L), last] - med
    return MeasurementStats(
        layers=int(L), offset_mean_mm=float(np.nanmean(layer_mean)), layer_sigma_mm=float(np.nanstd(layer_mean)),
        smooth_sigma_mm=float(np.sqrt(var_s)), white_sigma_mm=float(np.sqrt(max(var - var_s, 0.0))),
        start_bias_mm=float(np.nanmean(start)), stop_bias_mm=float(np.nanmean(stop)), lag_mm=lag,
        rms_mm=float(np.sqrt(np.nanmean(e * e))))


def build_measurement_statistics(build_dir: str | Path, first_layer: int = 1) -> MeasurementStats:
    """The statistics of a twin build folder (its store's heights and the twin states saved after each layer)."""
    from arcloop.loop.report import true_heights
    from arcloop.loop.store import BuildStore
    from arcloop.plan.plan import Plan

    build_dir = Path(build_dir)
    plan = Plan.load(build_dir / "plan.npz")
    store = BuildStore.open(build_dir / "build.sqlite", readonly=True)
    try:
        truth = true_heights(store)
        rows_m, rows_t, dirs = [], [], []
        for layer in sorted(truth):
            if layer < first_layer:
                continue
            hm = np.asarray(store.heights(layer)["height_mm"], float)
            if hm.size != plan.n_segments:
                continue
            rows_m.append(hm)
            rows_t.append(truth[layer])
            dirs.append(int(plan.directions[layer]))
    finally:
        store.close()
    if not rows_m:
        raise ValueError(f"{build_dir}: no measured layer with a true surface after layer {first_layer - 1}")
    pts = np.asarray(plan.path_xy, float)
    seg_len = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    return measurement_statistics(np.vstack(rows_m), np.vstack(rows_t), np.asarray(dirs), seg_len)
