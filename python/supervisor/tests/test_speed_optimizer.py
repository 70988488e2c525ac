"""arcloop.core.solve_speed_profile from Python: numpy in and out, ValueError naming the argument,
and an objective never worse than SciPy's L-BFGS-B run to tight tolerance on the same instances."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from arcloop import core

HOT = (-0.37, 1.215)
COLD = (-0.4619, 1.647)


def objective(v, dh, a, b, beta, alpha=0.0, v_prev=None, weights=None):
    """F(v) and its gradient, written here from the definition (independent of the C++ code)."""
    w = np.ones_like(dh) if weights is None else weights
    f = np.exp(b) * v**a
    r = dh - f
    dv = np.diff(v)
    F = float(np.sum(w * r * r) + beta * np.sum(dv * dv))
    g = -2.0 * w * r * a * f / v
    g[:-1] -= 2.0 * beta * dv
    g[1:] += 2.0 * beta * dv
    if alpha > 0.0:
        e = v - v_prev
        F += alpha * float(e @ e)
        g += 2.0 * alpha * e
    return F, g


def instance(n, model, beta, active, seed):
    """Bent-tube-like targets (a once-around variation of the increment) plus noise."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    s = 0.5 + 0.5 * np.sin(2 * np.pi * k / n + rng.uniform(0, 2 * np.pi))
    lo, hi = (0.7, 3.5) if active else ((1.3, 2.1) if model == HOT else (1.5, 2.9))
    dh = lo + (hi - lo) * s + rng.normal(0.0, 0.25 if active else 0.03, n)
    return dh, model[0], model[1], beta


def test_numpy_in_and_out():
    dh, a, b, beta = instance(48, HOT, 0.11, True, 1)
    r = core.solve_speed_profile(list(dh), a, b, 3, 17, beta)  # a list and ints are accepted
    assert isinstance(r.v, np.ndarray) and r.v.dtype == np.float64 and r.v.shape == (48,)
    assert r.active_lower.dtype == np.int64 and r.active_upper.dtype == np.int64
    assert r.converged is True and r.status == "solved"
    assert r.kkt_residual <= 1e-8
    assert np.all(r.v >= 3.0) and np.all(r.v <= 17.0)
    np.testing.assert_array_equal(r.active_lower, np.flatnonzero(r.v == 3.0))
    np.testing.assert_array_equal(r.active_upper, np.flatnonzero(r.v == 17.0))
    assert len(r.active_lower) + len(r.active_upper) > 0
    F, _ = objective(r.v, dh, a, b, beta)
    assert r.objective == pytest.approx(F, rel=1e-12)
    assert "SpeedProfileResult" in repr(r)


def test_scalar_and_array_bounds_agree_and_per_segment_bounds_hold():
    dh, a, b, beta = instance(60, COLD, 0.5, True, 2)
    r1 = core.solve_speed_profile(dh, a, b, 3.0, 17.0, beta)
    r2 = core.solve_speed_profile(dh, a, b, np.full(60, 3.0), np.full(60, 17.0), beta)
    np.testing.assert_array_equal(r1.v, r2.v)
    lo = np.linspace(3.0, 6.0, 60)
    hi = lo + np.linspace(8.0, 2.0, 60)
    r3 = core.solve_speed_profile(dh, a, b, lo, hi, beta)
    assert r3.converged and np.all(r3.v >= lo) and np.all(r3.v <= hi)


def test_beta_zero_reproduces_the_closed_form_inverse():
    dh, a, b, _ = instance(48, HOT, 0.0, False, 3)
    r = core.solve_speed_profile(dh, a, b, 3.0, 17.0, 0.0, v0=np.full(48, 16.0))
    v_star = np.exp((np.log(dh) - b) / a)
    assert np.all((v_star > 3.0) & (v_star < 17.0))
    np.testing.assert_allclose(r.v, v_star, rtol=1e-9)


def test_weights_alpha_and_v_prev():
    dh, a, b, beta = instance(30, COLD, 0.2, False, 4)
    w = np.ones(30)
    w[::5] = 0.0
    v_prev = np.full(30, 9.0)
    r = core.solve_speed_profile(dh, a, b, 3.0, 17.0, beta, alpha=0.05, v_prev=v_prev, weights=w)
    assert r.converged
    F, _ = objective(r.v, dh, a, b, beta, 0.05, v_prev, w)
    assert r.objective == pytest.approx(F, rel=1e-12)


def lbfgsb_tight(dh, a, b, beta, v0, lo=3.0, hi=17.0):
    res = minimize(objective, v0, args=(dh, a, b, beta), jac=True, method="L-BFGS-B",
                   bounds=[(lo, hi)] * len(dh),
                   options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 4000, "maxfun": 20000, "maxcor": 30})
    return res


# SciPy needs thousands of iterations on the stiffest instances (beta = 1e3), so those stay small here;
# the C++ tests cover n up to 5000 against NLopt and the KKT conditions.
SCIPY_CASES = [(n, beta, active) for n in (2, 7, 48, 150) for beta in (0.0, 0.11, 10.0, 1e3)
               for active in (False, True) if not (n > 48 and beta > 10.0)]


@pytest.mark.parametrize("n, beta, active", SCIPY_CASES)
def test_never_worse_than_scipy_lbfgsb_at_tight_tolerance(n, beta, active):
    model = HOT if (n + int(active)) % 2 else COLD
    dh, a, b, beta = instance(n, model, beta, active, 100 * n + int(beta) + int(active))
    v0 = np.clip(np.exp((np.log(np.clip(dh, 1e-3, None)) - b) / a), 3.0, 17.0)
    ours = core.solve_speed_profile(dh, a, b, 3.0, 17.0, beta, v0=v0)
    ref = lbfgsb_tight(dh, a, b, beta, v0)
    F_ours, _ = objective(ours.v, dh, a, b, beta)
    assert ours.converged, ours
    assert F_ours <= ref.fun + 1e-10 * (1.0 + abs(ref.fun)), (F_ours, ref.fun, ref.message)
    assert np.all(ours.v >= 3.0) and np.all(ours.v <= 17.0)


def test_not_worse_than_the_labs_lbfgsb_settings():
    """The lab's call: scipy.optimize.minimize(method='L-BFGS-B') with bounds, default options and a
    finite-difference gradient, from the nominal speeds."""
    dh, a, b, beta = instance(48, HOT, 0.11, True, 5)
    v_nom = np.clip(np.exp((np.log(1.6) - b) / a), 3, 17) * np.ones(48)
    lab = minimize(lambda v: objective(v, dh, a, b, beta)[0], v_nom, method="L-BFGS-B", bounds=[(3, 17)] * 48)
    ours = core.solve_speed_profile(dh, a, b, 3.0, 17.0, beta, v0=v_nom)
    assert ours.converged
    assert ours.objective <= lab.fun + 1e-12


def test_nlopt_solver_behind_the_same_call():
    dh, a, b, beta = instance(48, COLD, 0.11, True, 6)
    ours = core.solve_speed_profile(dh, a, b, 3.0, 17.0, beta)
    ref = core.solve_speed_profile(dh, a, b, 3.0, 17.0, beta, solver="nlopt")
    assert ref.status in {"solved", "solved_inaccurate", "max_iterations", "line_search_failed"}
    assert np.all(ref.v >= 3.0) and np.all(ref.v <= 17.0)
    assert ours.objective <= ref.objective + 1e-10
    assert ref.objective == pytest.approx(ours.objective, rel=1e-6)


def test_cannot_converge_says_so_and_stays_feasible():
    dh, a, b, beta = instance(200, COLD, 1e3, True, 7)
    r = core.solve_speed_profile(dh, a, b, 3.0, 17.0, beta, v0=np.linspace(0.5, 400.0, 200), max_iterations=1)
    assert not r.converged and r.status == "max_iterations"
    assert np.all(r.v >= 3.0) and np.all(r.v <= 17.0)


GOOD = dict(dh_target=np.full(5, 1.6), a=-0.37, b=1.215, v_min=3.0, v_max=17.0, beta=0.11)


@pytest.mark.parametrize(
    "change, argument",
    [
        ({"dh_target": np.array([1.6, np.nan, 1.6])}, "dh_target"),
        ({"dh_target": np.array([1.6, np.inf])}, "dh_target"),
        ({"dh_target": np.array([])}, "dh_target"),
        ({"dh_target": np.ones((2, 2))}, "dh_target"),
        ({"a": 0.0}, "a"),
        ({"a": 0.4}, "a"),
        ({"a": math.nan}, "a"),
        ({"b": math.inf}, "b"),
        ({"beta": -1.0}, "beta"),
        ({"beta": math.nan}, "beta"),
        ({"v_min": 0.0}, "v_min"),
        ({"v_min": -3.0}, "v_min"),
        ({"v_min": 17.0}, "v_min"),
        ({"v_min": 20.0}, "v_min"),
        ({"v_min": np.array([3.0, 3.0])}, "v_min"),
        ({"v_max": np.full(5, np.nan)}, "v_max"),
        ({"v_max": np.full(4, 17.0)}, "v_max"),
        ({"v0": np.array([5.0, 5.0, -1.0, 5.0, 5.0])}, "v0"),
        ({"v0": np.full(5, np.nan)}, "v0"),
        ({"v0": np.full(3, 5.0)}, "v0"),
        ({"weights": np.array([1.0, -1.0, 1.0, 1.0, 1.0])}, "weights"),
        ({"weights": np.ones(6)}, "weights"),
        ({"alpha": -0.5, "v_prev": np.full(5, 5.0)}, "alpha"),
        ({"alpha": 0.5}, "v_prev"),
        ({"alpha": 0.5, "v_prev": np.zeros(5)}, "v_prev"),
        ({"solver": "magic"}, "solver"),
    ],
)
def test_invalid_input_raises_value_error_naming_the_argument(change, argument):
    kwargs = dict(GOOD)
    kwargs.update(change)
    with pytest.raises(ValueError, match=rf"^{argument}\b"):
        core.solve_speed_profile(**kwargs)


def test_tridiagonal_box_qp_matches_kkt():
    rng = np.random.default_rng(8)
    n = 400
    off = np.full(n - 1, -2.0 * 5.0)
    diag = np.full(n, 20.0) + rng.uniform(0.01, 1.0, n)
    diag[0] -= 10.0
    diag[-1] -= 10.0
    q = rng.normal(0, 3, n)
    lo, hi = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    out = core.solve_tridiagonal_box_qp(diag, off, q, lo, hi)
    p = out["p"]
    assert out["converged"]
    z = diag * p + q
    z[:-1] += off * p[1:]
    z[1:] += off * p[:-1]
    free = (p > lo) & (p < hi)
    assert np.max(np.abs(z[free])) < 1e-9
    assert np.all(z[p == lo] >= -1e-9) and np.all(z[p == hi] <= 1e-9)
