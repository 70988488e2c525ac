"""The control law, one pure function per step (docs/process.md, control law), used by every build and experiment.

    e[i-1]     = h[i-1] - h_d[i-1]                 the last layer's measured error (mm, NaN = not measured)
    dh_d[i]    = dh_nom[i] - e[i-1]                the corrected increment of each segment (mm)
    v[i]       = argmin ||W (dh_d - f(v))||^2 + beta ||D v||^2,  v_min <= v <= v_max
                                                   (solved by the daemon's speed service, cpp/optimizer)

A segment with no measurement keeps its nominal target and weight 0: it follows its neighbours
through the smoothness term instead of a guessed error. A profile that is not certified (not
converged, wrong size, out of bounds) is never sent: the lab's fallback, the nominal speeds.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class LayerTargets:
    """What the optimiser is asked to reach on one layer."""

    dh_target_mm: np.ndarray     #: corrected increment per segment (mm)
    weights: np.ndarray          #: 1 where the previous layer was measured, 0 where not
    measured_segments: int


def corrected_targets(dh_nom_mm: np.ndarray, e_prev_mm: np.ndarray | None) -> LayerTargets:
    """``dh_d = dh_nom - e_prev`` where measured; nominal target with weight 0 where not (or no previous layer)."""
    dh_nom = np.asarray(dh_nom_mm, float)
    if e_prev_mm is None:
        return LayerTargets(dh_nom.copy(), np.zeros_like(dh_nom), 0)
    e = np.asarray(e_prev_mm, float)
    if e.shape != dh_nom.shape:
        raise ValueError(f"e_prev: expected {dh_nom.size} errors (one per segment), got shape {e.shape}")
    measured = np.isfinite(e)
    return LayerTargets(dh_nom - np.where(measured, e, 0.0), measured.astype(float), int(measured.sum()))


def speed_request(targets: LayerTargets, v_nom_mm_s: np.ndarray, a: float, b: float, v_min_mm_s: float,
                  v_max_mm_s: float, beta: float) -> dict[str, Any]:
    """The ``speed/plan`` request of one layer (the nominal speeds, clipped, as the initial guess)."""
    return {"dh_target": targets.dh_target_mm.tolist(), "a": a, "b": b, "v_min": v_min_mm_s, "v_max": v_max_mm_s,
            "beta": beta, "v0": np.clip(np.asarray(v_nom_mm_s, float), v_min_mm_s, v_max_mm_s).tolist(),
            "weights": targets.weights.tolist()}


def certified_speeds(answer: dict[str, Any], n_segments: int, v_min_mm_s: float,
                     v_max_mm_s: float) -> np.ndarray | None:
    """The answer's speeds if they are a certified profile (converged, one per segment, within the
    bounds), else None: the caller then sends the nominal speeds."""
    v = np.asarray(answer.get("v", []), float)
    ok = (bool(answer.get("converged")) and v.shape == (n_segments,) and bool(np.all(np.isfinite(v)))
          and bool(np.all((v >= v_min_mm_s - 1e-9) & (v <= v_max_mm_s + 1e-9))))
    return v if ok else None
