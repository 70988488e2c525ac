"""Iterative learning control across layers: a per-segment correction of the model's prediction.

The layers repeat (same path, alternating direction), so what the model gets wrong at a segment
on one layer it gets wrong again on the next layer of the same direction: the arc start's
deficit, the thick side's extra heat. Per direction d and segment k the correction c[d, k]
(log space: the plant deposits exp(c) times what the model predicts) is learnt from the
prediction's residual r = ln dh_measured - ln dh_model(v) of each layer of that direction:

    c[d] <- c[d] + gain * (S r - c[d])       S: circular 3-tap smoothing (1/4, 1/2, 1/4)

a first-order filter of the residual (gain < 1 averages the measurement noise over layers;
S takes the segment-to-segment noise out; the seam, one or two segments wide, is kept by
applying S only off ``sharp`` segments). Segments without a residual keep their correction.
"""
from __future__ import annotations

import numpy as np


def smooth_circular(r: np.ndarray, sharp: np.ndarray | None = None) -> np.ndarray:
    """(r[k-1] + 2 r[k] + r[k+1]) / 4 around the closed path; ``sharp`` segments keep their own value
    and do not leak into their neighbours. NaN entries are left out (the weights renormalised)."""
    r = np.asarray(r, float)
    good = np.isfinite(r)
    keep = np.zeros(r.size, bool) if sharp is None else np.asarray(sharp, bool)
    use = good & ~keep
    x = np.where(use, r, 0.0)
    wgt = use.astype(float)
    num = 2 * x + np.roll(x, 1) + np.roll(x, -1)
    den = 2 * wgt + np.roll(wgt, 1) + np.roll(wgt, -1)
    out = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    out = np.where(keep, r, out)
    return np.where(good, out, np.nan)


def ilc_update(c: np.ndarray, residual: np.ndarray, gain: float, sharp: np.ndarray | None = None) -> np.ndarray:
    """The correction after one more layer: ``c + gain * (S r - c)`` where ``S r`` is known, else ``c``."""
    if not 0.0 <= gain <= 1.0:
        raise ValueError(f"ILC gain: expected 0..1, got {gain}")
    s = smooth_circular(residual, sharp)
    c = np.asarray(c, float)
    return np.where(np.isfinite(s), c + gain * (s - c), c)
