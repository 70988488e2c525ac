"""Speed-profile optimizer benchmark: arcloop's active-set SQP next to its baselines, in one run.

For n = 48, 500, 5000 segments of bent-tube-like layers (docs/process.md, control law: nominal increments between
dh_min = 1.486 and dh_max = 1.859 mm around the tube, minus a random height error of the previous
layer; hot model a=-0.37, b=1.215 and cold model a=-0.4619, b=1.647 alternating; bounds 3..17 mm/s;
beta = 0.11; initial guess = the nominal speeds, as the lab did) it prints median solve times of

  ours        arcloop.core.solve_speed_profile (C++ time of the solve, and the Python call's wall time),
              from the nominal speeds, from its default start, and from the previous layer's answer
  nlopt       the same C++ interface with NLopt LD_LBFGS (the reference solver of the tests)
  scipy-lab   scipy.optimize.minimize(method="L-BFGS-B", bounds, default options, finite-difference
              gradient): the lab's call
  scipy-grad  the same with the analytic gradient (a fairer SciPy)
  osqp        OSQP on one convexified (Gauss-Newton) QP subproblem at the initial guess, next to our
              tridiagonal active-set QP on the same QP

with the objective each reaches and the ratios. Targets (issue 4): at n = 48 ours >= 100x faster than
scipy-lab at an equal or better objective; ours(5000) / ours(48) <= 150.

Run: PYTHONPATH=python/supervisor .venv/bin/python bench/speed_optimizer_bench.py [--quick]
"""
from __future__ import annotations

import os

# One BLAS thread: OpenBLAS' idle worker threads spin after each BLAS call and, on a 2-core machine,
# steal the core the C++ solve runs on (that inflated our medians 2-4x). Set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from arcloop import core

HOT = (-0.37, 1.215)
COLD = (-0.4619, 1.647)
DH_MIN, DH_MAX = 1.486, 1.859
V_MIN, V_MAX, BETA = 3.0, 17.0, 0.11


def layer_instance(n: int, seed: int):
    """One corrected layer: nominal bent-tube increments minus the previous layer's height error."""
    rng = np.random.default_rng(seed)
    a, b = HOT if seed % 2 == 0 else COLD
    phi = 2 * np.pi * (np.arange(n) + 0.5) / n
    dh_nom = 0.5 * (DH_MIN + DH_MAX) + 0.5 * (DH_MAX - DH_MIN) * np.cos(phi)
    # Height error of the previous layer: a slow drift plus per-segment noise (mm).
    err = 0.25 * np.sin(phi * rng.integers(1, 4) + rng.uniform(0, 2 * np.pi)) + rng.normal(0.0, 0.08, n)
    dh = dh_nom - err
    v_nom = np.clip(np.exp((np.log(dh_nom) - b) / a), V_MIN, V_MAX)
    return dh, a, b, v_nom


def objective(v, dh, a, b, beta):
    f = np.exp(b) * v**a
    r = dh - f
    dv = np.diff(v)
    return float(r @ r + beta * (dv @ dv))


def objective_and_gradient(v, dh, a, b, beta):
    f = np.exp(b) * v**a
    r = dh - f
    dv = np.diff(v)
    g = -2.0 * r * a * f / v
    g[:-1] -= 2.0 * beta * dv
    g[1:] += 2.0 * beta * dv
    return float(r @ r + beta * (dv @ dv)), g


def gauss_newton_qp(v, dh, a, b, beta):
    """The convexified subproblem at v: min g.p + 1/2 p.H p, v_min - v <= p <= v_max - v, with
    H = 2 J^T J + 2 beta D^T D (tridiagonal)."""
    n = len(v)
    f = np.exp(b) * v**a
    fp = a * f / v
    _, g = objective_and_gradient(v, dh, a, b, beta)
    deg = np.full(n, 2.0)
    deg[0] = deg[-1] = 1.0
    diag = 2.0 * fp * fp + 2.0 * beta * deg
    off = np.full(n - 1, -2.0 * beta)
    return diag, off, g, V_MIN - v, V_MAX - v


def qp_value(p, diag, off, g):
    hp = diag * p
    hp[:-1] += off * p[1:]
    hp[1:] += off * p[:-1]
    return float(g @ p + 0.5 * p @ hp)


@contextlib.contextmanager
def c_stdout_silenced():
    """OSQP's C code prints a polishing note to fd 1 even with verbose=False."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return times, out


def bench_n(n: int, instances: int, reps: dict, skip_scipy_lab: bool):
    rows = {k: {"t": [], "F": [], "ok": []} for k in ("ours", "ours_default", "ours_warm", "ours_wall", "nlopt",
                                                          "scipy-lab", "scipy-grad", "osqp", "osqp_solve",
                                                          "ours_qp")}
    import osqp

    for i in range(instances):
        dh, a, b, v_nom = layer_instance(n, 1000 * n + i)
        # ours: C++ solve time from the result, Python wall time of the call.
        wall, r = timed(lambda: core.solve_speed_profile(dh, a, b, V_MIN, V_MAX, BETA, v0=v_nom), reps["ours"])
        cxx = [core.solve_speed_profile(dh, a, b, V_MIN, V_MAX, BETA, v0=v_nom).solve_time
               for _ in range(reps["ours"])]
        rows["ours"]["t"] += cxx
        rows["ours_wall"]["t"] += wall
        F_ours = objective(r.v, dh, a, b, BETA)
        rows["ours"]["F"].append(F_ours)
        rows["ours"]["ok"].append(r.converged)
        # ours from its default start (the closed-form inverse clipped into the bounds, v0=None).
        rd = core.solve_speed_profile(dh, a, b, V_MIN, V_MAX, BETA)
        rows["ours_default"]["t"] += [core.solve_speed_profile(dh, a, b, V_MIN, V_MAX, BETA).solve_time
                                      for _ in range(reps["ours"])]
        rows["ours_default"]["F"].append(objective(rd.v, dh, a, b, BETA))
        rows["ours_default"]["ok"].append(rd.converged)
        # ours in the closed loop: v0 = the previous layer's answer (same part, another height error).
        dh_prev, _, _, _ = layer_instance(n, 1000 * n + i + 500)
        v_prev_layer = core.solve_speed_profile(dh_prev, a, b, V_MIN, V_MAX, BETA, v0=v_nom).v
        rw = core.solve_speed_profile(dh, a, b, V_MIN, V_MAX, BETA, v0=v_prev_layer)
        rows["ours_warm"]["t"] += [core.solve_speed_profile(dh, a, b, V_MIN, V_MAX, BETA, v0=v_prev_layer).solve_time
                                   for _ in range(reps["ours"])]
        rows["ours_warm"]["F"].append(objective(rw.v, dh, a, b, BETA))
        rows["ours_warm"]["ok"].append(rw.converged)
        # NLopt LD_LBFGS behind the same C++ interface.
        rn = None
        t = []
        for _ in range(reps["nlopt"]):
            rn = core.solve_speed_profile(dh, a, b, V_MIN, V_MAX, BETA, v0=v_nom, solver="nlopt")
            t.append(rn.solve_time)
        rows["nlopt"]["t"] += t
        rows["nlopt"]["F"].append(objective(rn.v, dh, a, b, BETA))
        # SciPy as the lab called it.
        bounds = [(V_MIN, V_MAX)] * n
        if not skip_scipy_lab:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t, res = timed(lambda: minimize(objective, v_nom, args=(dh, a, b, BETA), method="L-BFGS-B",
                                                bounds=bounds), reps["scipy-lab"])
            rows["scipy-lab"]["t"] += t
            rows["scipy-lab"]["F"].append(float(res.fun))
            rows["scipy-lab"]["ok"].append(bool(res.success))
        t, res = timed(lambda: minimize(objective_and_gradient, v_nom, args=(dh, a, b, BETA), jac=True,
                                        method="L-BFGS-B", bounds=bounds), reps["scipy-grad"])
        rows["scipy-grad"]["t"] += t
        rows["scipy-grad"]["F"].append(float(res.fun))
        # One Gauss-Newton QP at the initial guess: OSQP vs our tridiagonal active-set QP.
        diag, off, g, lo, hi = gauss_newton_qp(v_nom, dh, a, b, BETA)
        P = sp.diags([off, diag, off], [-1, 0, 1], format="csc")
        P_upper = sp.triu(P, format="csc")
        A = sp.identity(n, format="csc")

        def run_osqp():
            prob = osqp.OSQP()
            prob.setup(P_upper, g, A, lo, hi, verbose=False, eps_abs=1e-9, eps_rel=1e-9, polishing=True,
                       max_iter=20000)
            return prob.solve()

        with c_stdout_silenced():
            t, res = timed(run_osqp, reps["osqp"])
        rows["osqp"]["t"] += t
        rows["osqp_solve"]["t"].append(res.info.solve_time)
        rows["osqp"]["F"].append(qp_value(np.clip(res.x, lo, hi), diag, off, g))
        t = []
        for _ in range(reps["ours"]):
            q = core.solve_tridiagonal_box_qp(diag, off, g, lo, hi)
            t.append(q["solve_time"])
        rows["ours_qp"]["t"] += t
        rows["ours_qp"]["F"].append(qp_value(q["p"], diag, off, g))
    return rows


def fmt_t(seconds):
    if seconds is None:
        return "-"
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:8.2f} ms"
    return f"{seconds:8.2f} s "


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats; no finite-difference SciPy at n=5000")
    ap.add_argument("--sizes", type=int, nargs="+", default=[48, 500, 5000])
    args = ap.parse_args()
    med = {}
    objs = {}
    print("speed-profile optimizer: bent-tube-like layers, beta=0.11, bounds 3..17 mm/s, start = nominal speeds")
    print(f"{'n':>5} | {'method':<28} | {'median time':>11} | {'mean objective':>16} | {'vs ours':>9}")
    for n in args.sizes:
        big = n >= 5000
        reps = {"ours": 20 if big else 200, "nlopt": 2 if big else 10, "scipy-lab": 1 if big else 3,
                "scipy-grad": 2 if big else 5, "osqp": 3 if big else 20}
        if args.quick:
            reps = {k: max(1, v // 4) for k, v in reps.items()}
        instances = 2 if big else 4
        rows = bench_n(n, instances, reps, skip_scipy_lab=(big and args.quick))
        m = {k: (statistics.median(v["t"]) if v["t"] else None) for k, v in rows.items()}
        med[n] = m
        objs[n] = {k: (float(np.mean(v["F"])) if v["F"] else None) for k, v in rows.items()}
        labels = [("ours", "ours (C++ solve)"), ("ours_default", "ours, default start (C++)"),
                  ("ours_warm", "ours, v0 = previous layer"),
                  ("ours_wall", "ours (Python call)"), ("nlopt", "NLopt LD_LBFGS"),
                  ("scipy-lab", "SciPy L-BFGS-B, lab settings"), ("scipy-grad", "SciPy L-BFGS-B, analytic grad"),
                  ("ours_qp", "ours: one GN QP"), ("osqp", "OSQP: same QP (setup+solve)"),
                  ("osqp_solve", "OSQP: same QP (solve only)")]
        for key, label in labels:
            t = m[key]
            ref = m["ours_qp"] if key.startswith("osqp") else m["ours"]
            ratio = f"{t / ref:8.1f}x" if (t is not None and ref) else "-"
            F = objs[n].get(key)
            Fs = f"{F:16.10f}" if F is not None else " " * 16
            print(f"{n:>5} | {label:<28} | {fmt_t(t):>11} | {Fs} | {ratio:>9}")
        F_ours = np.array(rows["ours"]["F"])
        for key in ("nlopt", "scipy-lab", "scipy-grad"):
            if rows[key]["F"]:
                d = np.array(rows[key]["F"]) - F_ours
                print(f"{'':>5}   objective(ours) - objective({key}) per instance: min {-d.max():+.3e}, "
                      f"max {-d.min():+.3e} (negative = ours lower)")
        ok = rows["ours"]["ok"] + rows["ours_default"]["ok"] + rows["ours_warm"]["ok"]
        print(f"{'':>5}   ours converged on {sum(ok)}/{len(ok)} solves (3 starts); "
              f"QP objective ours - OSQP: {np.mean(np.array(rows['ours_qp']['F']) - np.array(rows['osqp']['F'])):+.3e}")
    print()
    if 48 in med and med[48]["scipy-lab"] is not None:
        s = med[48]["scipy-lab"] / med[48]["ours"]
        sw = med[48]["scipy-lab"] / med[48]["ours_wall"]
        eq = objs[48]["ours"] <= objs[48]["scipy-lab"] + 1e-12
        print(f"target n=48: SciPy lab / ours = {s:.0f}x (C++ time), {sw:.0f}x (Python call) "
              f"[>= 100x: {'met' if sw >= 100 and eq else 'NOT met'}; objective ours <= lab: {eq}]")
    if 48 in med and 5000 in med:
        for key, what in (("ours", "start = nominal speeds"), ("ours_default", "default start"),
                          ("ours_warm", "v0 = previous layer")):
            g = med[5000][key] / med[48][key]
            print(f"target linear growth ({what}): ours(5000) / ours(48) = {g:.1f}x (C++ time) [<= 150x: "
                  f"{'met' if g <= 150 else 'NOT met'}]; per segment {med[48][key] / 48 * 1e9:.0f} ns at n=48, "
                  f"{med[5000][key] / 5000 * 1e9:.0f} ns at n=5000")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
