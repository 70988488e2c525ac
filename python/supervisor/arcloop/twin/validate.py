"""Where the twin's plant is validated: leave-one-run-out prediction of the real builds, with intervals.

``arcloop twin validate --out DIR`` (writes ``DIR/validation.json`` and ``DIR/validation.md``).

Method
- Leave one run out: the plant is fitted (``calibrate.fit_plant_full``, windowed replay) on two of the
  three real builds, its noise estimated on those two only, and the third is predicted by an
  open-loop replay of its commanded speeds from its measured first layer (no reset from its
  measurements afterwards), heights compared per layer and per segment.
- Prediction intervals by bootstrap, three parts per draw: (1) parametric: a parameter vector from a
  normal with the fit's cluster-robust (sandwich) covariance, clusters = one layer of one run (the
  residuals of a layer are correlated along the path), parameters at a bound held there; (2) the
  plant's bead and measurement noise on (the draw's own seed); (3) residual-based model error: the
  training runs' windowed-replay errors drift within a window (the model's increment is off by a
  little per layer, differently in each stretch of a build); the per-segment drift rates (mm/layer) of
  every training window are a pool, and every ``window`` layers of the held-out replay add the drift of
  a window drawn from it (a block bootstrap of the residuals, along-path correlation kept), the pool
  shrunk by the share of its mean square that the plant's own noise gives (measured the same way on
  the plant's noisy replays of the training runs: that noise is drawn in (2) already). The interval of a
  figure is the ``(1-level)/2`` and ``(1+level)/2`` quantiles over the draws; the coverage is the
  fraction of the held-out real figures inside their intervals (per layer, per layer and segment).
- One-step-ahead increments by speed: the plant restarted from the measured heights every layer
  (window 1) with the held-out fold's parameters; the residual of the next measured height, binned
  by the segment's commanded speed, shows where in 3-17 mm/s the deposition law is supported.
- Identifiability: the stand-off loss (its sandwich standard error and a profile: refit with it held
  at fixed values), and the assumed inter-layer time (refit at several values: the data carry no clock).
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arcloop.twin import calibrate as cal
from arcloop.twin.plant import PlantParams, steady_hotness

log = logging.getLogger("arcloop.twin.validate")

SPEED_BINS = (3.0, 4.0, 5.0, 7.0, 9.0, 12.0, 17.01)
SHOW_LAYERS = (10, 25, 50, 75, 105)
BEAD_PRIOR_MM = 0.2     # bead noise per layer when the open-loop build (its only estimator) is held out
STANDOFF_INDEX = cal.FIT_NAMES.index("standoff_loss_per_mm")
NOISE_DRAWS = 4         # noisy replays per training run that measure the noise share of the drift pool


def parameter_covariance(fit: cal.FitResult, robust: bool = True) -> np.ndarray:
    """Covariance of the fitted x (FIT_NAMES coordinates); zero rows/columns for fixed or bound parameters.

    robust: the sandwich ``A^-1 B A^-1`` with ``A = J'J`` and ``B`` the sum over layers of the outer
    products of ``J_c' r_c`` (clusters of ``fit.block`` residuals); else ``s^2 (J'J)^-1``."""
    n = fit.x.size
    tol = 1e-6 * (cal.HI - cal.LO)
    free = [i for i in range(n) if i not in fit.fixed
            and fit.x[i] - cal.LO[i] > tol[i] and cal.HI[i] - fit.x[i] > tol[i]]
    cov = np.zeros((n, n))
    if not free:
        return cov
    J = fit.jac[:, free]
    r = fit.residuals
    a_inv = np.linalg.pinv(J.T @ J)
    if robust:
        k = fit.block
        m = r.size // k
        scores = np.einsum("cki,ck->ci", J[:m * k].reshape(m, k, -1), r[:m * k].reshape(m, k))
        c = a_inv @ (scores.T @ scores) @ a_inv
    else:
        c = a_inv * float(r @ r) / max(r.size - len(free), 1)
    cov[np.ix_(free, free)] = c
    return cov


def draw_parameters(fit: cal.FitResult, cov: np.ndarray, draws: int, rng: np.random.Generator) -> np.ndarray:
    """``draws`` parameter vectors ~ N(x, cov), clipped to the fit's bounds (row 0 is x itself)."""
    xs = np.repeat(fit.x[None, :], draws, axis=0)
    free = np.flatnonzero(np.diag(cov) > 0)     # held parameters stay exactly where they are
    if free.size:
        c = cov[np.ix_(free, free)]
        # eigh, not cholesky: a sandwich covariance may be near singular
        vals, vecs = np.linalg.eigh((c + c.T) / 2)
        root = vecs * np.sqrt(np.clip(vals, 0.0, None))
        xs[1:, free] += rng.standard_normal((draws - 1, free.size)) @ root.T
    return np.clip(xs, cal.LO, cal.HI)


def interval(samples: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(low, median, high) over axis 0 (NaN-aware quantiles)."""
    q = np.nanquantile(samples, [(1 - level) / 2, 0.5, (1 + level) / 2], axis=0)
    return q[0], q[1], q[2]


def coverage(real: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Fraction of the finite real values inside [lo, hi]."""
    ok = np.isfinite(real) & np.isfinite(lo) & np.isfinite(hi)
    if not ok.any():
        return float("nan")
    return float(np.mean((real[ok] >= lo[ok]) & (real[ok] <= hi[ok])))


def mean_increment(err: np.ndarray, dh_nom: np.ndarray) -> np.ndarray:
    """Per-layer mean increment (mm) from measured height errors (layers 2..n)."""
    return np.nanmean(np.diff(err, axis=-2), axis=-1) + float(dh_nom.mean())


def training_base(train: list[cal.RealRun], dh_nom: np.ndarray, base: PlantParams) -> PlantParams:
    """The base parameters with the measurement and bead noise estimated on ``train`` only."""
    noise, bead_mm, _ = cal.estimate_measurement_noise(train)
    if not any(r.short == "OH" for r in train):
        bead_mm = BEAD_PRIOR_MM
    return dataclasses.replace(base, measurement=noise, bead_noise_log_sigma=float(bead_mm / np.mean(dh_nom)))


def window_drifts(params: PlantParams, runs: list[cal.RealRun], dh_nom: np.ndarray, window: int,
                  interlayer_s: float = cal.INTERLAYER_S, denoise: bool = False,
                  seed: int = 0) -> np.ndarray:
    """Per-segment drift rates (mm/layer) of the real-minus-twin height error within every window of the
    windowed replay of ``runs`` (rows: windows, columns: segments; least-squares slopes).

    denoise: the plant's own bead and measurement noise drift too (and the bootstrap draws them
    already): the same rates are measured on the plant's noisy replays of ``runs`` in place of the
    real data, and the pool is shrunk by sqrt(1 - their mean square / the real one's)."""
    pool = _drifts(params, runs, dh_nom, window, interlayer_s)
    if not denoise:
        return pool
    p = dataclasses.replace(params, samples_per_segment=4)
    fakes = [cal.RealRun(r.name, r.speed, cal.replay(p, r, dh_nom, noise=True, seed=seed + 1000 + 10 * i + k,
                                                     interlayer_s=interlayer_s), r.direction)
             for i, r in enumerate(runs) for k in range(NOISE_DRAWS)]
    noise = _drifts(params, fakes, dh_nom, window, interlayer_s)
    share = float(np.mean(noise ** 2) / max(float(np.mean(pool ** 2)), 1e-12))
    return pool * float(np.sqrt(max(0.0, 1.0 - share)))


def _drifts(params: PlantParams, runs: list[cal.RealRun], dh_nom: np.ndarray, window: int,
            interlayer_s: float) -> np.ndarray:
    p = dataclasses.replace(params, samples_per_segment=4)
    rows = []
    for r in runs:
        d = r.error - cal.replay(p, r, dh_nom, window=window, interlayer_s=interlayer_s)
        for start in range(0, r.layers, window):
            # the window's layers start..start+window-1 grow from the surface reset to the measured one at
            # layer start-1 (layer 0 for the first window), where the difference is 0 by construction
            blk = d[start:start + window] if start == 0 else np.vstack([np.zeros((1, d.shape[1])),
                                                                       d[start:start + window]])
            if blk.shape[0] < 4:
                continue
            t = np.arange(blk.shape[0], dtype=float) - (blk.shape[0] - 1) / 2
            ok = np.isfinite(blk)
            mean = np.nansum(blk, axis=0) / np.maximum(ok.sum(axis=0), 1)
            tt = np.where(ok, t[:, None], 0.0)
            slope = np.nansum(np.where(ok, (blk - mean) * tt, 0.0), axis=0) / np.maximum((tt ** 2).sum(axis=0), 1e-9)
            rows.append(np.where(ok.sum(axis=0) >= 4, slope, 0.0))
    return np.array(rows) if rows else np.zeros((1, dh_nom.size))


def model_error_paths(pool: np.ndarray, layers: int, window: int, draws: int, rng: np.random.Generator) -> np.ndarray:
    """(draws, layers, segments) cumulative model-error offsets: every ``window`` layers a drift rate drawn
    from ``pool`` (row 0, the point prediction, gets none)."""
    out = np.zeros((draws, layers, pool.shape[1]))
    for k in range(1, draws):
        rate = np.zeros((layers, pool.shape[1]))
        for start in range(1, layers, window):
            rate[start:start + window] = pool[rng.integers(pool.shape[0])]
        out[k] = np.cumsum(rate, axis=0)
    return out


def predict_run(fit: cal.FitResult, held: cal.RealRun, dh_nom: np.ndarray, draws: int = 40, level: float = 0.9,
                seed: int = 0, interlayer_s: float = cal.INTERLAYER_S, train: list[cal.RealRun] | None = None,
                window: int = 15, sim_draws: int = 0) -> dict:
    """The open-loop replay of ``held``'s commanded speeds through ``fit``'s plant, with bootstrap intervals
    (model error from the windowed replay of ``train``; none without it)."""
    rng = np.random.default_rng(seed)
    cov = parameter_covariance(fit)
    xs = draw_parameters(fit, cov, draws, rng)
    base = dataclasses.replace(fit.params, samples_per_segment=4)
    point = cal.replay(base, held, dh_nom, window=None, interlayer_s=interlayer_s)
    sims = np.stack([cal.replay(cal.params_from_x(x, base), held, dh_nom, window=None, noise=True, seed=seed + k,
                                interlayer_s=interlayer_s) for k, x in enumerate(xs)])
    pool = (window_drifts(fit.params, train, dh_nom, window, interlayer_s, denoise=True, seed=seed) if train
            else np.zeros((1, dh_nom.size)))
    sims = sims + model_error_paths(pool, held.layers, window, draws, rng)
    real = held.error
    rm_real, rm_sims = cal.per_layer_rmse(real), np.sqrt(np.nanmean(sims ** 2, axis=2))
    rm_point = cal.per_layer_rmse(point)
    rlo, rmed, rhi = interval(rm_sims, level)
    slo, _, shi = interval(sims, level)
    mn_real, mn_sims = np.nanmean(real, axis=1), np.nanmean(sims, axis=2)
    mlo, mmed, mhi = interval(mn_sims, level)
    inc_real, inc_sims = mean_increment(real, dh_nom), mean_increment(sims, dh_nom)
    blocks = []
    for lo, hi in ((2, 10), (11, 30), (31, 60), (61, held.layers)):
        hi = min(hi, held.layers)
        if lo > hi:
            break
        sl = slice(lo - 2, hi - 1)
        b_sims = np.nanmean(inc_sims[:, sl], axis=1)
        b_lo, b_med, b_hi = interval(b_sims, level)
        blocks.append({"layers": f"{lo}-{hi}", "real_mm": float(np.nanmean(inc_real[sl])),
                       "pred_mm": float(b_med), "lo_mm": float(b_lo), "hi_mm": float(b_hi)})
    d_seg = (point - real)[1:]
    show = [i for i in SHOW_LAYERS if i <= held.layers]
    sim = {}
    if sim_draws:
        # the held-out case built by the twin with the controller in the loop (in process), one parameter
        # draw and seed per build: what a closed-loop run's RMS error is predicted to be
        from arcloop.experiments.paper_cases import CASES_OF_RUN, run_case

        curves = np.stack([run_case(CASES_OF_RUN[held.short], layers=held.layers, params=cal.params_from_x(x, base),
                                    seed=seed + k).rmse_mm[:held.layers] for k, x in enumerate(xs[:sim_draws])])
        clo, cmed, chi = interval(curves, level)
        nl = min(curves.shape[1], rm_real.size)
        sim = {"sim_draws": int(sim_draws), "sim_rmse_pred_mm": [float(cmed[i - 1]) for i in show],
               "sim_rmse_lo_mm": [float(clo[i - 1]) for i in show], "sim_rmse_hi_mm": [float(chi[i - 1]) for i in show],
               "sim_rmse_coverage": coverage(rm_real[1:nl], clo[1:nl], chi[1:nl]),
               "sim_rmse_curve_diff_mm": float(np.sqrt(np.nanmean((cmed[:nl] - rm_real[:nl])[1:] ** 2)))}
    return {
        "held_out": held.short, "trained_on": fit.info["runs"], "draws": int(draws), "level": level,
        "rmse_layers": show,
        "rmse_real_mm": [float(rm_real[i - 1]) for i in show],
        "rmse_pred_mm": [float(rmed[i - 1]) for i in show],
        "rmse_lo_mm": [float(rlo[i - 1]) for i in show],
        "rmse_hi_mm": [float(rhi[i - 1]) for i in show],
        "rmse_point_mm": [float(rm_point[i - 1]) for i in show],
        "final_rel_error_point": float(abs(rm_point[-1] - rm_real[-1]) / rm_real[-1]),
        "rmse_coverage": coverage(rm_real[1:], rlo[1:], rhi[1:]),
        "mean_real_mm": [float(mn_real[i - 1]) for i in show],
        "mean_pred_mm": [float(mmed[i - 1]) for i in show],
        "mean_lo_mm": [float(mlo[i - 1]) for i in show],
        "mean_hi_mm": [float(mhi[i - 1]) for i in show],
        "mean_coverage": coverage(mn_real[1:], mlo[1:], mhi[1:]),
        "model_error_windows": int(pool.shape[0]) if train else 0,
        "model_error_rate_mm_per_layer": float(np.sqrt(np.mean(pool ** 2))) if train else 0.0,
        "rmse_curve_diff_mm": float(np.sqrt(np.nanmean((rmed - rm_real)[1:] ** 2))),
        "final_rel_error": float(abs(rmed[-1] - rm_real[-1]) / rm_real[-1]),
        "segment_coverage": coverage(real[1:], slo[1:], shi[1:]),
        "segment_point_rms_mm": float(np.sqrt(np.nanmean(d_seg ** 2))),
        "segment_interval_width_mm": float(np.nanmean((shi - slo)[1:])),
        "increment_blocks": blocks,
        **sim,
        "increment_coverage": coverage(np.array([b["real_mm"] for b in blocks]),
                                       np.array([b["lo_mm"] for b in blocks]), np.array([b["hi_mm"] for b in blocks])),
    }


def one_step_by_speed(params: PlantParams, held: cal.RealRun, dh_nom: np.ndarray,
                      interlayer_s: float = cal.INTERLAYER_S) -> list[dict]:
    """Residuals (real - twin) of the next measured height, the plant restarted from the measured heights
    every layer, binned by commanded speed (mm/s)."""
    p = dataclasses.replace(params, samples_per_segment=4)
    pred = cal.replay(p, held, dh_nom, window=1, interlayer_s=interlayer_s)
    res = (held.error - pred)[1:]
    v = held.speed[1:]
    out = []
    for lo, hi in zip(SPEED_BINS[:-1], SPEED_BINS[1:]):
        m = (v >= lo) & (v < hi) & np.isfinite(res)
        n = int(m.sum())
        out.append({"speed_mm_s": f"{lo:g}-{min(hi, 17.0):g}", "n": n,
                    "bias_mm": float(np.mean(res[m])) if n else None,
                    "rms_mm": float(np.sqrt(np.mean(res[m] ** 2))) if n else None})
    return out


def speed_coverage(runs: list[cal.RealRun]) -> dict:
    """Segments per speed bin (layers 2..n) of each run."""
    return {r.short: [int(np.sum((r.speed[1:] >= lo) & (r.speed[1:] < hi)))
                      for lo, hi in zip(SPEED_BINS[:-1], SPEED_BINS[1:])] for r in runs}


def read_ir_mean(data_dir: Path, name: str) -> np.ndarray | None:
    """Per-layer mean of the real runs' ``avg_temp`` column (IR camera counts), None if absent."""
    d = np.genfromtxt(data_dir / f"{name}.csv", delimiter=",", names=True)
    if "avg_temp" not in (d.dtype.names or ()):
        return None
    lay = d["layer"].astype(int)
    return np.array([np.nanmean(d["avg_temp"][lay == k]) for k in np.unique(lay)])


def leave_one_out(runs: list[cal.RealRun], dh_nom: np.ndarray, base: PlantParams, window: int = 15,
                  max_nfev: int = 400, draws: int = 40, level: float = 0.9, seed: int = 0,
                  interlayer_s: float = cal.INTERLAYER_S, sim_draws: int = 0) -> dict:
    """Fit on all runs but one, predict that one; for each run. Returns {held: figures}."""
    out = {}
    for held in runs:
        train = [r for r in runs if r is not held]
        fit = cal.fit_plant_full(train, dh_nom, training_base(train, dh_nom, base), window=window,
                                 max_nfev=max_nfev, interlayer_s=interlayer_s)
        fig = predict_run(fit, held, dh_nom, draws=draws, level=level, seed=seed, interlayer_s=interlayer_s,
                          train=train, window=window, sim_draws=sim_draws)
        fig["fit_rms_mm"] = fit.info["cost_rms_mm"]
        fig["nfev"] = fit.info["nfev"]
        cov = parameter_covariance(fit)
        fig["params"] = {n: float(fit.x[i]) for i, n in enumerate(cal.FIT_NAMES)}
        fig["param_se"] = {n: float(np.sqrt(cov[i, i])) for i, n in enumerate(cal.FIT_NAMES)}
        fig["one_step_by_speed"] = one_step_by_speed(fit.params, held, dh_nom, interlayer_s)
        out[held.short] = fig
        log.info("held out %s: final RMSE real %.2f pred %.2f [%.2f, %.2f], coverage per layer %.2f per segment %.2f",
                 held.short, fig["rmse_real_mm"][-1], fig["rmse_pred_mm"][-1], fig["rmse_lo_mm"][-1],
                 fig["rmse_hi_mm"][-1], fig["rmse_coverage"], fig["segment_coverage"])
    return out


def loo_score(loo: dict) -> dict:
    """The figures models are compared on: means over the held-out runs."""
    v = list(loo.values())
    return {"segment_point_rms_mm": float(np.mean([f["segment_point_rms_mm"] for f in v])),
            "rmse_curve_diff_mm": float(np.mean([f["rmse_curve_diff_mm"] for f in v])),
            "final_rel_error": float(np.mean([f["final_rel_error"] for f in v])),
            "final_rel_error_point": float(np.mean([f["final_rel_error_point"] for f in v])),
            "rmse_coverage": float(np.mean([f["rmse_coverage"] for f in v])),
            "sim_rmse_curve_diff_mm": float(np.mean([f.get("sim_rmse_curve_diff_mm", np.nan) for f in v])),
            "sim_rmse_coverage": float(np.mean([f.get("sim_rmse_coverage", np.nan) for f in v])),
            "mean_coverage": float(np.mean([f["mean_coverage"] for f in v])),
            "segment_coverage": float(np.mean([f["segment_coverage"] for f in v]))}


def standoff_profile(runs: list[cal.RealRun], dh_nom: np.ndarray, base: PlantParams, values: tuple[float, ...],
                     window: int, max_nfev: int) -> list[dict]:
    """Refit with the stand-off loss held at each value: the cost says whether the data pin it down."""
    rows = []
    for v in values:
        f = cal.fit_plant_full(runs, dh_nom, base, window=window, max_nfev=max_nfev, fixed={STANDOFF_INDEX: v})
        rows.append({"standoff_loss_per_mm": v, "cost_rms_mm": f.info["cost_rms_mm"]})
    return rows


def dwell_sensitivity(runs: list[cal.RealRun], dh_nom: np.ndarray, base: PlantParams, values: tuple[float, ...],
                      window: int, max_nfev: int) -> list[dict]:
    """Refit at each assumed inter-layer time: cost, tau, hot energy, steady hotness of the OH cycle."""
    rows = []
    arc_s = float(np.sum(cal.SEGMENT_LENGTH_MM / runs[0].speed[1]))
    for s in values:
        f = cal.fit_plant_full(runs, dh_nom, base, window=window, max_nfev=max_nfev, interlayer_s=s)
        rows.append({"interlayer_s": s, "cost_rms_mm": f.info["cost_rms_mm"], "tau_s": f.params.tau_s,
                     "hot_energy_j": f.params.hot_energy_j,
                     "steady_hotness_oh": steady_hotness(f.params, arc_s, s)})
    return rows


def validate(data_dir: str | Path, laws: tuple[str, ...] = ("linear", "saturating"), window: int = 15,
             max_nfev: int = 400, draws: int = 40, level: float = 0.9, profiles: bool = True,
             layers: int | None = None, sim_draws: int = 20, out=print) -> dict:
    """The whole validation (see the module docstring). ``layers``: only the first n layers (tests)."""
    data_dir = Path(data_dir)
    runs = cal.read_runs(data_dir)
    if layers:
        runs = [cal.RealRun(r.name, r.speed[:layers], r.error[:layers], r.direction[:layers]) for r in runs]
    dh_nom = cal.nominal_increment(runs)
    report: dict = {"data": str(data_dir), "window_layers": window, "draws": draws, "level": level,
                    "interlayer_s": cal.INTERLAYER_S, "speed_bins_mm_s": list(SPEED_BINS),
                    "segments_per_speed_bin": speed_coverage(runs), "models": {}}
    for law in laws:
        base = dataclasses.replace(PlantParams(), hotness_law=law)
        loo = leave_one_out(runs, dh_nom, base, window=window, max_nfev=max_nfev, draws=draws, level=level,
                            sim_draws=min(sim_draws, draws))
        full = cal.fit_plant_full(runs, dh_nom, training_base(runs, dh_nom, base), window=window, max_nfev=max_nfev)
        cov = parameter_covariance(full)
        arc = {r.short: float(np.median(np.sum(cal.SEGMENT_LENGTH_MM / r.speed[1:], axis=1))) for r in runs}
        hot = {r.short: cal.replay_hotness(full.params, r, dh_nom) for r in runs}
        ir = {}
        for r in runs:
            m = read_ir_mean(data_dir, r.name)
            if m is not None and m.size >= r.layers:
                ir[r.short] = float(np.corrcoef(m[:r.layers], hot[r.short])[0, 1])
        report["models"][law] = {
            "loo": loo, "score": loo_score(loo),
            "full_fit": {"cost_rms_mm": full.info["cost_rms_mm"], "nfev": full.info["nfev"],
                         "params": {n: float(full.x[i]) for i, n in enumerate(cal.FIT_NAMES)},
                         "se_robust": {n: float(np.sqrt(cov[i, i])) for i, n in enumerate(cal.FIT_NAMES)},
                         "tau_s": full.params.tau_s, "hot_energy_j": full.params.hot_energy_j},
            "hotness": {k: {"after_5": float(w[min(4, w.size - 1)]), "after_20": float(w[min(19, w.size - 1)]),
                            "final": float(w[-1]), "max": float(w.max())} for k, w in hot.items()},
            "steady_hotness": {k: steady_hotness(full.params, a, cal.INTERLAYER_S) for k, a in arc.items()},
            "ir_avg_temp_corr": ir,
        }
        s = report["models"][law]["score"]
        out(f"{law}: leave-one-out per-segment RMS {s['segment_point_rms_mm']:.3f} mm, per-layer RMSE curve "
            f"diff {s['rmse_curve_diff_mm']:.3f} mm, final rel. error {100 * s['final_rel_error']:.0f} %, coverage "
            f"per layer RMSE {s['rmse_coverage']:.2f}, mean {s['mean_coverage']:.2f}, per segment "
            f"{s['segment_coverage']:.2f}")
    if profiles:
        base = dataclasses.replace(PlantParams(), hotness_law=laws[0])
        b = training_base(runs, dh_nom, base)
        report["standoff_profile"] = standoff_profile(runs, dh_nom, b, (0.0, 0.005, 0.01, 0.02), window, max_nfev)
        report["dwell_sensitivity"] = dwell_sensitivity(runs, dh_nom, b, (5.0, 10.0, 20.0, 40.0), window, max_nfev)
    return report


def markdown(report: dict) -> str:
    """The tables of docs/twin.md from a report."""
    lines = [f"# Twin validation ({report['data']})", ""]
    pct = int(round(100 * report["level"]))
    for law, m in report["models"].items():
        s = m["score"]
        lines += [f"## hotness_law: {law}", "",
                  f"Leave-one-out scores: per-segment RMS {s['segment_point_rms_mm']:.3f} mm, per-layer RMSE curve "
                  f"difference {s['rmse_curve_diff_mm']:.3f} mm, final relative error "
                  f"{100 * s['final_rel_error']:.0f} %, {pct} % interval coverage per layer {s['rmse_coverage']:.2f}, "
                  f"per segment {s['segment_coverage']:.2f}", "",
                  "| held out (fit on) | figure | " + " | ".join(f"layer {i}" for i in SHOW_LAYERS)
                  + " | coverage (all layers) |",
                  "|---|---|" + "---|" * (len(SHOW_LAYERS) + 1)]
        for k, f in m["loo"].items():
            lines.append(f"| {k} ({'+'.join(f['trained_on'])}) | RMS error, point (noise-free replay) | "
                         + " | ".join(f"{x:.2f}" for x in f["rmse_point_mm"]) + " | |")
            for what, key, cov in (("RMS error", "rmse", "rmse_coverage"), ("mean error", "mean", "mean_coverage")):
                cells = [f"{p:.2f} [{lo:.2f}, {hi:.2f}] (real {r:.2f})" for p, lo, hi, r in
                         zip(f[f"{key}_pred_mm"], f[f"{key}_lo_mm"], f[f"{key}_hi_mm"], f[f"{key}_real_mm"])]
                lines.append(f"| {k} ({'+'.join(f['trained_on'])}) | {what} | " + " | ".join(cells)
                             + f" | {f[cov]:.2f} |")
            if "sim_rmse_pred_mm" in f:
                cells = [f"{p:.2f} [{lo:.2f}, {hi:.2f}] (real {r:.2f})" for p, lo, hi, r in
                         zip(f["sim_rmse_pred_mm"], f["sim_rmse_lo_mm"], f["sim_rmse_hi_mm"], f["rmse_real_mm"])]
                lines.append(f"| {k} | RMS error, simulated build ({f['sim_draws']}) | " + " | ".join(cells)
                             + f" | {f['sim_rmse_coverage']:.2f} |")
            lines.append(f"| {k} | per segment | point prediction RMS {f['segment_point_rms_mm']:.2f} mm, mean "
                         f"interval width {f['segment_interval_width_mm']:.2f} mm | | | | | {f['segment_coverage']:.2f} |")
        lines += ["", "| held out | layers | real mean increment | predicted [interval] |", "|---|---|---|---|"]
        for k, f in m["loo"].items():
            for b in f["increment_blocks"]:
                lines.append(f"| {k} | {b['layers']} | {b['real_mm']:.3f} | {b['pred_mm']:.3f} "
                             f"[{b['lo_mm']:.3f}, {b['hi_mm']:.3f}] |")
        bins = [f"{lo:g}-{min(hi, 17.0):g}" for lo, hi in zip(report["speed_bins_mm_s"][:-1],
                                                               report["speed_bins_mm_s"][1:])]
        lines += ["", "One-step-ahead residual of the held-out run's next measured height by commanded speed "
                  "(bias / RMS mm, n):", "", "| held out | " + " | ".join(bins) + " |", "|---|" + "---|" * len(bins)]
        for k, f in m["loo"].items():
            cells = [("-" if c["n"] == 0 else f"{c['bias_mm']:+.2f} / {c['rms_mm']:.2f} ({c['n']})")
                     for c in f["one_step_by_speed"]]
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
        h = m["hotness"]
        lines += ["", "Hotness of the full fit (replay): " + ", ".join(
            f"{k} {v['after_5']:.2f} / {v['after_20']:.2f} / {v['final']:.2f} (layers 5 / 20 / last)"
            for k, v in h.items()) + "; steady state of heat in and out: " + ", ".join(
            f"{k} {v:.2f}" for k, v in m["steady_hotness"].items()) + "; correlation with the real per-layer IR "
            "avg_temp: " + ", ".join(f"{k} {v:+.2f}" for k, v in m["ir_avg_temp_corr"].items()), ""]
    lines += ["## Segments per speed bin (layers 2..n)", "", "| run | " + " | ".join(bins) + " |",
              "|---|" + "---|" * len(bins)]
    for k, c in report["segments_per_speed_bin"].items():
        lines.append(f"| {k} | " + " | ".join(str(x) for x in c) + " |")
    if "standoff_profile" in report:
        lines += ["", "Stand-off loss profile (refit of the rest on all three runs): " + ", ".join(
            f"{r['standoff_loss_per_mm']:g}/mm -> {r['cost_rms_mm']:.4f} mm" for r in report["standoff_profile"]),
            "", "Inter-layer time (assumed; refit): " + ", ".join(
            f"{r['interlayer_s']:g} s -> cost {r['cost_rms_mm']:.4f} mm, tau {r['tau_s']:.0f} s, steady w(OH) "
            f"{r['steady_hotness_oh']:.2f}" for r in report["dwell_sensitivity"])]
    return "\n".join(lines) + "\n"
