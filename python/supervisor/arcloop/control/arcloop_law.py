"""arcloop's controller: the lab's error feedback on a model that learns, globally and per segment.

Per layer i (docs/control.md):

    e[i-1]         the last layer's measured error (mm)
    T[k]         = dh_nom[k] - K e[i-1, k]                          the increment to reach (mm)
    (a, b)         RLS with forgetting on every measured (ln v, ln dh) pair so far      (rls.py)
    c[d, k]        the per-segment, per-direction learned residual of that model        (ilc.py)
    request      = T[k] exp(-c[d_i, k]) with the model (a, b)        (the optimiser's f(v) = exp(b) v^a)

so the daemon's optimizer solves exp(b + c[d,k]) v^a = T[k]: the prediction corrected per segment
without a per-segment model in the solver. Every measured height first loses the measurement's known
seam bias (the process YAML's ``seam_bias``: the arc start and the arc stop read high), on the
layer's first and last segment in travel order (:func:`debias`): left in, unity feedback would
steer the seam's true height to minus the bias. The measured increment of layer j is
``h[j] - h[j-1]`` (both measured); the base layer (another feed) and the increments of a layer
whose predecessor was not measured teach nothing.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from arcloop.control.base import LayerData, Request
from arcloop.control.ilc import ilc_update
from arcloop.control.rls import Rls
from arcloop.loop.control_law import LayerTargets


@dataclass(frozen=True)
class ArcloopGains:
    #: K: share of the last layer's measured error corrected in one layer; above 1 because the next layer's
    #: pool spreads a local error into its neighbours (reflow), so a unity correction comes back short
    error_gain: float = 1.1
    ilc: bool = True               #: learn the per-segment, per-direction correction c
    ilc_gain: float = 0.05         #: its learning gain per layer (0..1): slow, it averages ~20 layers' noise
    rls: bool = True               #: learn the global model (a, b) online
    rls_forgetting: float = 0.9    #: forgetting factor per layer
    rls_sigma_a: float = 0.05      #: prior std of the exponent a around the process model's
    rls_sigma_b: float = 0.3       #: prior std of the intercept b (ln mm)
    per_direction: bool = False    #: one correction per travel direction (else one per segment)
    seam_average: bool = False     #: feed back the mean of the last two layers' error on the seam segments
    sharp_seam: bool = False       #: the path's first and last segments (the arc start/stop seam) unsmoothed
    #: smoothness weight ((mm/s)^-2; None: the loop settings', 0.11 the lab's): lower gives the seam local
    #: speed freedom (the optimiser has one global weight)
    beta: float | None = 0.01
    dh_band: float = 3.0           #: increments outside [dh_nom / band, dh_nom * band] teach nothing
    seam_bias_start_mm: float = 0.0   #: measured minus true height on the arc start segment (mm)
    seam_bias_stop_mm: float = 0.0    #: the same on the arc stop segment (mm)


def debias(layer: LayerData, start_mm: float, stop_mm: float) -> LayerData:
    """``layer`` with the seam's measurement bias taken out of its heights and errors: ``start_mm`` on
    its first segment in travel order, ``stop_mm`` on its last (direction +1: segment 0 first)."""
    if start_mm == 0.0 and stop_mm == 0.0:
        return layer
    n = layer.height_mm.size
    first, last = (0, n - 1) if layer.direction >= 0 else (n - 1, 0)
    bias = np.zeros(n)
    bias[first] += start_mm
    bias[last] += stop_mm
    return dataclasses.replace(layer, height_mm=layer.height_mm - bias, error_mm=layer.error_mm - bias)


def measured_increments(history: Sequence[LayerData]) -> list[tuple[LayerData, np.ndarray]]:
    """(layer, h[j] - h[j-1]) for each angled layer j of ``history`` whose predecessor is also in it."""
    out = []
    for prev, cur in zip(history[:-1], history[1:]):
        if cur.layer != prev.layer + 1 or cur.is_base:
            continue
        out.append((cur, cur.height_mm - prev.height_mm))
    return out


class ArcloopController:
    name = "arcloop"

    def __init__(self, a: float, b: float, beta: float, gains: ArcloopGains | None = None) -> None:
        self.a0, self.b0 = float(a), float(b)
        self.g = gains or ArcloopGains()
        self.beta = float(self.g.beta if self.g.beta is not None else beta)
        #: what learn() made of a history: its layers, the RLS and c after them (only a speed-up: a new
        #: controller, e.g. after a resume, learns the same from the store's layers)
        self._cache: tuple[tuple[int, ...], Rls, dict[int, np.ndarray], int] | None = None

    def learn(self, history: Sequence[LayerData], dh_nom: np.ndarray) -> tuple[np.ndarray, dict[int, np.ndarray], int]:
        """(theta = (a, b), c per direction, layers learnt from) after every measured increment in ``history``."""
        g = self.g
        n = dh_nom.size
        incs = measured_increments(history)
        layers = tuple(cur.layer for cur, _ in incs)
        sharp = np.zeros(n, bool)
        if g.sharp_seam:
            sharp[[0, -1]] = True
        if self._cache is not None and layers[:len(self._cache[0])] == self._cache[0]:
            done, rls, c, used = self._cache
            rls = Rls(rls.theta.copy(), rls.P.copy(), rls.lam)
            c = {d: v.copy() for d, v in c.items()}
        else:
            done, used = (), 0
            rls = Rls.start(np.array([self.a0, self.b0]), np.diag([g.rls_sigma_a ** 2, g.rls_sigma_b ** 2]),
                            g.rls_forgetting)
            c = {1: np.zeros(n), -1: np.zeros(n)}
        for cur, dh in incs[len(done):]:
            ok = np.isfinite(dh) & (dh > dh_nom / g.dh_band) & (dh < dh_nom * g.dh_band) & (cur.v_mm_s > 0)
            if not ok.any():
                continue
            used += 1
            lv = np.log(cur.v_mm_s)
            ldh = np.where(ok, np.log(np.where(ok, dh, 1.0)), np.nan)
            d = cur.direction if g.per_direction else 1
            cd = c[d]
            if g.rls:
                rls.forget()
                fit = ok & ~sharp
                rls.update_batch(np.column_stack([lv[fit], np.ones(fit.sum())]), ldh[fit] - cd[fit])
            if g.ilc:
                a, b = rls.theta
                c[d] = ilc_update(cd, ldh - (a * lv + b), g.ilc_gain, sharp)
        self._cache = (layers, Rls(rls.theta.copy(), rls.P.copy(), rls.lam), {d: v.copy() for d, v in c.items()}, used)
        return rls.theta.copy(), c, used

    def request(self, i: int, pl: dict, history: Sequence[LayerData]) -> Request:
        dh_nom = np.asarray(pl["dh_nom"], float)
        history = [debias(h, self.g.seam_bias_start_mm, self.g.seam_bias_stop_mm) for h in history]
        prev = history[-1] if history and history[-1].layer == i - 1 else None
        if prev is None:
            return Request(LayerTargets(dh_nom.copy(), np.zeros_like(dh_nom), 0), self.a0, self.b0, self.beta,
                           {"controller": "arcloop", "reason": "no previous layer measured"})
        theta, c, used = self.learn(history, dh_nom)
        e = prev.error_mm.copy()
        if self.g.seam_average and len(history) >= 2 and history[-2].layer == i - 2:
            # the seam's measurement bias differs between the arc's start and stop, which alternate:
            # the mean of two layers feeds back the height, not the alternation
            e2 = history[-2].error_mm
            for k in (0, e.size - 1):
                if np.isfinite(e[k]) and np.isfinite(e2[k]):
                    e[k] = 0.5 * (e[k] + e2[k])
        measured = np.isfinite(e)
        target = dh_nom - self.g.error_gain * np.where(measured, e, 0.0)
        target = np.maximum(target, 0.05 * dh_nom)   # a negative increment cannot be asked of the arc
        cd = c[int(pl["direction"]) if self.g.per_direction else 1]
        scaled = target * np.exp(-cd)
        targets = LayerTargets(scaled, measured.astype(float), int(measured.sum()))
        a, b = min(float(theta[0]), -0.05), float(theta[1])   # the optimiser's model needs a < 0
        info = {"controller": "arcloop", "a": a, "b": b, "layers_learnt": used,
                "c_min": float(cd.min()), "c_max": float(cd.max())}
        return Request(targets, a, b, self.beta, info, goal_mm=target)
