"""Fitting the twin's plant to the real bent-tube builds (``arcloop twin calibrate``).

Data (``rpi_bent_tube/*.csv``, one row per layer and segment, segments in travel order):
three 105-layer builds of the 45 degree tube (open loop with the hot model, closed loop with
the cold and with the hot model) and the cold calibration pairs.

Method
- The nominal increment of every segment is the open-loop run's commanded speed through the
  hot model (that run's speeds are ``f_hot^-1(dh_nom)``), so the plan needs no geometry here.
- Layer direction: the CSVs list segments in travel order; reverse layers are flipped back to
  path order before anything else.
- Deposition parameters (thermal time constant and hot energy, the tube's exponent offset,
  direction gain, arc start/stop, reflow, stand-off loss, initial energy) are fitted by
  least squares on the height errors of a *windowed replay*: the plant (noise off) deposits the
  real commanded speeds, restarting from the measured heights every ``window`` layers, and
  its heights are compared with the measured ones. Heights, not the measured increments,
  are compared: the real ``dh`` is a difference of two noisy heights, and in closed loop the
  next speed depends on that noise, which biases any regression on (v, dh) pairs.
- Measurement noise from the layer-to-layer differences of the height error: independent
  measurement noise ``n`` makes ``cov(de_i, de_{i+1}) = -var(n)``; its per-layer common part,
  its correlation along the path and the white part come from the same covariances.
- Hotness: no hand cap (``PlantParams.hotness_law``); the heat balance of the lumped model bounds it
  (``plant.steady_hotness``). The data carry no clock, so the time between layers is assumed
  (``INTERLAYER_S``); ``arcloop twin validate`` refits at other values and holds the fit to
  leave-one-run-out prediction with intervals.
- The cold calibration pairs are refitted robustly (Theil-Sen on logs: the failed
  5 mm/s -> 0.16 mm bead does not drag it) and compared with the published cold model.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arcloop.twin.plant import COLD, HOT, MeasurementNoise, Plant, PlantParams, steady_hotness

log = logging.getLogger("arcloop.twin.calibrate")

RUNS = ("open_loop_hot_model", "closed_loop_cold_model", "closed_loop_hot_model")
SHORT = {"open_loop_hot_model": "OH", "closed_loop_cold_model": "CC", "closed_loop_hot_model": "CH"}
REAL_FINAL_RMSE = {"OH": 10.55, "CC": 1.18, "CH": 0.57}   # docs/process.md, real data
SEGMENT_LENGTH_MM = np.pi * 50.0 / 50.0                    # 50 points on the D=50 mm circle
# torch return between layers: assumed. Neither rpi_bent_tube (per layer and segment, no clock) nor
# rpi_flame_tracks (per frame: layer, job line, position, no clock) carries a timestamp
INTERLAYER_S = 10.0


@dataclass
class RealRun:
    """One real build, arrays (layers, segments) in path order (reverse layers flipped)."""

    name: str
    speed: np.ndarray      # commanded speed (mm/s)
    error: np.ndarray      # measured height minus desired (mm), NaN where missing
    direction: np.ndarray  # +1 / -1 per layer

    @property
    def short(self) -> str:
        return SHORT.get(self.name, self.name)

    @property
    def layers(self) -> int:
        return self.speed.shape[0]


def read_run(path: str | Path) -> RealRun:
    """Reads one build CSV; errors name the file and what is wrong."""
    path = Path(path)
    try:
        d = np.genfromtxt(path, delimiter=",", names=True)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read: {e}") from None
    need = ("layer", "segment", "dir", "vel_set", "error")
    missing = [c for c in need if c not in (d.dtype.names or ())]
    if missing:
        raise ValueError(f"{path}: missing columns {missing} (expected {list(need)})")
    layers = np.unique(d["layer"].astype(int))
    segs = np.unique(d["segment"].astype(int))
    nl, ns = layers.size, segs.size
    if d.size != nl * ns:
        raise ValueError(f"{path}: expected {nl} x {ns} rows, got {d.size}")
    order = np.lexsort((d["segment"], d["layer"]))
    d = d[order]
    v = d["vel_set"].reshape(nl, ns).copy()
    e = d["error"].reshape(nl, ns).copy()
    dirs = np.where(d["dir"].reshape(nl, ns)[:, 0] > 0.5, 1, -1)
    if np.any(~np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"{path}: vel_set must be positive everywhere")
    rev = dirs < 0
    v[rev] = v[rev][:, ::-1]
    e[rev] = e[rev][:, ::-1]
    return RealRun(path.stem, v, e, dirs)


def read_runs(data_dir: str | Path) -> list[RealRun]:
    data_dir = Path(data_dir)
    return [read_run(data_dir / f"{name}.csv") for name in RUNS]


def nominal_increment(runs: list[RealRun]) -> np.ndarray:
    """dh_nom per segment (path order) from the open-loop hot run's speeds."""
    oh = next(r for r in runs if r.short == "OH")
    dh = HOT.dh(oh.speed)
    if np.ptp(dh, axis=0).max() > 1e-3:
        raise ValueError("open_loop_hot_model: speeds differ between layers; cannot take the nominal plan")
    return dh.mean(axis=0)


def fit_cold_calibration(path: str | Path) -> dict:
    """Theil-Sen fit of ln h = a ln v + b on the cold calibration pairs."""
    d = np.genfromtxt(path, delimiter=",", names=True)
    x, y = np.log(d["torch_speed_mm_s"]), np.log(d["bead_height_mm"])
    slopes = [(y[j] - y[i]) / (x[j] - x[i]) for i in range(x.size) for j in range(i + 1, x.size) if x[j] != x[i]]
    a = float(np.median(slopes))
    b = float(np.median(y - a * x))
    resid = y - (a * x + b)
    mad = float(np.median(np.abs(resid - np.median(resid)))) * 1.4826
    return {"a": a, "b": b, "pairs": int(x.size), "robust_sigma_log": mad,
            "outliers": int(np.sum(np.abs(resid) > 4 * max(mad, 1e-6)))}


# ---- replay ----------------------------------------------------------------------------
FIT_NAMES = ("log_tau_s", "log_hot_energy_j", "speed_exponent_offset", "direction_log_gain", "start_deficit",
             "stop_excess", "reflow", "standoff_loss_per_mm", "initial_energy_frac",
             "start_bias_mm", "stop_bias_mm", "lag_mm")
X0 = np.array([np.log(600.0), np.log(3e5), 0.0, 0.0, 0.2, 0.2, 0.1, 0.01, 0.2, 0.0, 0.0, 0.0])
LO = np.array([np.log(30.0), np.log(1e4), -0.6, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0, -5.0, -5.0, -15.0])
HI = np.array([np.log(2e4), np.log(1e8), 0.6, 0.2, 0.95, 3.0, 0.45, 0.2, 1.0, 5.0, 5.0, 15.0])
SCALE = np.array([1, 1, .1, .05, .2, .2, .1, .01, .2, .5, .5, 1.0])


def params_from_x(x: np.ndarray, base: PlantParams) -> PlantParams:
    tau, e_hot = float(np.exp(x[0])), float(np.exp(x[1]))
    steady = base.arc_power_w * tau
    return dataclasses.replace(
        base, tau_s=tau, hot_energy_j=e_hot, speed_exponent_offset=float(x[2]), direction_log_gain=float(x[3]),
        start_deficit=float(x[4]), stop_excess=float(x[5]), reflow=float(x[6]), standoff_loss_per_mm=float(x[7]),
        initial_energy_j=float(x[8]) * steady, hotness_max=None,
        measurement=dataclasses.replace(base.measurement, start_bias_mm=float(x[9]), stop_bias_mm=float(x[10]),
                                        lag_mm=float(x[11])))


def replay(params: PlantParams, run: RealRun, dh_nom: np.ndarray, window: int | None = None,
           noise: bool = False, seed: int = 0, increments: bool = False, interlayer_s: float = INTERLAYER_S):
    """Measured height errors (layers, segments) of the plant depositing the run's real speeds.

    The plant's true heights plus the measurement's start/stop biases (noise off unless
    ``noise``). Layer 1 starts from the measured heights; with ``window`` the surface is reset to the
    measured heights every ``window`` layers (windowed replay), else it runs free.
    """
    n = dh_nom.size
    plant = Plant(params, n, SEGMENT_LENGTH_MM, seed=seed)
    e_start = _fill(run.error[0])
    plant.set_surface(dh_nom + e_start)
    out = np.full(run.error.shape, np.nan)
    out[0] = e_start
    inc = np.full(run.error.shape, np.nan)
    for i in range(1, run.layers):
        h_prev_plan = i * dh_nom
        if window and i % window == 0 and np.isfinite(run.error[i - 1]).sum() > n // 2:
            measured = _fill(run.error[i - 1], plant.segment_heights() - h_prev_plan)
            plant.set_surface(h_prev_plan + measured - plant.measurement_bias(int(run.direction[i - 1])))
        plant.cool(interlayer_s)
        res = plant.deposit_layer(run.speed[i], int(run.direction[i]), planned_surface_mm=h_prev_plan, noise=noise)
        d = int(run.direction[i])
        h_meas = plant.measure(direction=d) if noise else plant.lagged_heights(d) + plant.measurement_bias(d)
        out[i] = h_meas - (i + 1) * dh_nom
        inc[i] = res.dh_mm
    return (out, inc) if increments else out


def replay_hotness(params: PlantParams, run: RealRun, dh_nom: np.ndarray,
                   interlayer_s: float = INTERLAYER_S) -> np.ndarray:
    """The plant's hotness w at the end of every layer of a replay of the run's speeds."""
    plant = Plant(dataclasses.replace(params, samples_per_segment=2), dh_nom.size, SEGMENT_LENGTH_MM)
    plant.set_surface(dh_nom)
    w = np.zeros(run.layers)
    w[0] = plant.hotness
    for i in range(1, run.layers):
        plant.cool(interlayer_s)
        plant.deposit_layer(run.speed[i], int(run.direction[i]), noise=False)
        w[i] = plant.hotness
    return w


def _fill(row: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    row = np.asarray(row, dtype=float).copy()
    bad = ~np.isfinite(row)
    if bad.any():
        if fallback is not None:
            row[bad] = fallback[bad]
        else:
            idx = np.arange(row.size)
            row[bad] = np.interp(idx[bad], idx[~bad], row[~bad], period=row.size)
    return row


@dataclass
class FitResult:
    """A least-squares fit of the plant: the parameters, the report, and what the uncertainty needs."""

    params: PlantParams
    info: dict
    x: np.ndarray              # the solution in the fit's coordinates (FIT_NAMES)
    jac: np.ndarray            # Jacobian of the residuals at x (residuals x parameters)
    residuals: np.ndarray      # (mm), in blocks of ``block`` values (one layer of one run)
    block: int                 # residuals per layer (the segments)
    fixed: tuple[int, ...]     # indices of FIT_NAMES held at X0 (not fitted)


def fit_plant_full(runs: list[RealRun], dh_nom: np.ndarray, base: PlantParams, window: int = 15,
                   max_nfev: int = 400, interlayer_s: float = INTERLAYER_S,
                   fixed: dict[int, float] | None = None) -> FitResult:
    """Least-squares fit of the deposition parameters on the windowed replay of ``runs``.

    ``fixed``: parameters (index into FIT_NAMES -> value) held, not fitted (a profile)."""
    from scipy.optimize import least_squares

    fit_base = dataclasses.replace(base, samples_per_segment=4)
    fixed = dict(fixed or {})
    free = np.array([i for i in range(X0.size) if i not in fixed], dtype=int)
    x_full = X0.copy()
    for i, v in fixed.items():
        x_full[i] = v

    def expand(xf: np.ndarray) -> np.ndarray:
        x = x_full.copy()
        x[free] = xf
        return x

    def residuals(xf: np.ndarray) -> np.ndarray:
        p = params_from_x(expand(xf), fit_base)
        out = []
        for r in runs:
            e = replay(p, r, dh_nom, window=window, interlayer_s=interlayer_s)
            d = (e - r.error)[1:]
            out.append(np.where(np.isfinite(d), d, 0.0).ravel())
        return np.concatenate(out)

    sol = least_squares(residuals, np.clip(X0[free], LO[free], HI[free]), bounds=(LO[free], HI[free]),
                        x_scale=SCALE[free], max_nfev=max_nfev, diff_step=1e-3)
    x = expand(sol.x)
    p = params_from_x(x, base)
    info = {"cost_rms_mm": float(np.sqrt(np.mean(sol.fun ** 2))), "nfev": int(sol.nfev), "status": int(sol.status),
            "runs": [r.short for r in runs], "window_layers": window, "interlayer_s": float(interlayer_s),
            "hotness_law": base.hotness_law}
    jac = np.zeros((sol.fun.size, X0.size))
    jac[:, free] = sol.jac
    return FitResult(p, info, x, jac, sol.fun.copy(), dh_nom.size, tuple(sorted(fixed)))


def fit_plant(runs: list[RealRun], dh_nom: np.ndarray, base: PlantParams, window: int = 15,
              max_nfev: int = 400, interlayer_s: float = INTERLAYER_S) -> tuple[PlantParams, dict]:
    """Least-squares fit of the deposition parameters on the windowed replay of ``runs``."""
    f = fit_plant_full(runs, dh_nom, base, window, max_nfev, interlayer_s)
    return f.params, f.info


def estimate_measurement_noise(runs: list[RealRun], first_layer: int = 5,
                               last_layer: int = 100) -> tuple[MeasurementNoise, float, dict]:
    """Measurement noise of the heights (per-layer offset, correlated along the path, white) in mm.

    The second difference across layers ``s_i = e_i - (e_{i-1} + e_{i+1})/2`` removes the part's
    slowly changing shape; what alternates with the travel direction (the measurement lag, a
    systematic pattern) is removed per segment; for independent noise of std sigma on every
    layer the rest has variance 1.5 sigma^2 (bead noise adds sigma_b^2/2 and is counted as
    measurement, so the estimate is an upper bound). Its layer mean gives the per-layer offset,
    its lag-1 correlation along the path the correlated part. Seam segments are left out.
    """
    rows = []
    for r in runs:
        e = r.error[first_layer:last_layer]
        d = r.direction[first_layer:last_layer]
        s = (e[1:-1] - 0.5 * (e[:-2] + e[2:]))[:, 1:-1]
        dd = d[1:-1, None]
        s = s - np.nanmean(s * dd, axis=0)[None, :] * dd
        m = np.nanmean(s, axis=1)
        res = s - m[:, None]
        var_res = float(np.nanmean(res * res))
        rho1 = float(np.nanmean(res[:, 1:] * res[:, :-1]) / var_res)
        rows.append((r.short, float(np.nanvar(m)) / 1.5, var_res / 1.5, rho1))
    med = lambda xs: float(np.median(xs))  # noqa: E731
    var_l, var_p, rho = med([x[1] for x in rows]), med([x[2] for x in rows]), med([x[3] for x in rows])
    # second differences make white noise anti-correlated along nothing; a positive lag-1
    # correlation is the correlated part: var_s = rho * var_p, correlation length 1 segment
    var_s = max(rho, 0.0) * var_p
    noise = MeasurementNoise(layer_sigma_mm=float(np.sqrt(var_l)), smooth_sigma_mm=float(np.sqrt(var_s)),
                             smooth_corr_segments=1.0, white_sigma_mm=float(np.sqrt(max(var_p - var_s, 0.0))))
    per_run = {name: {"total_mm": float(np.sqrt(vl + vp)), "layer_offset_mm": float(np.sqrt(vl)),
                      "path_lag1_corr": rh} for name, vl, vp, rh in rows}
    return noise, bead_random_walk(runs), per_run


def bead_random_walk(runs: list[RealRun], first_layer: int = 5, last_layer: int = 60) -> float:
    """Bead-to-bead noise (mm per layer) from the open-loop build: its heights are a random walk.

    Per segment, a quadratic trend over the layers is removed; then var(r_{i+W} - r_i) =
    2 var(n) + W sigma_b^2 for W = 1..8, and the slope in W is sigma_b^2.
    """
    oh = next((r for r in runs if r.short == "OH"), None)
    if oh is None:
        return 0.0
    e = oh.error[first_layer:last_layer, 1:-1]
    t = np.arange(e.shape[0], dtype=float)
    A = np.c_[np.ones_like(t), t, t * t]
    r = np.full_like(e, np.nan)
    for k in range(e.shape[1]):
        ok = np.isfinite(e[:, k])
        coef = np.linalg.lstsq(A[ok], e[ok, k], rcond=None)[0]
        r[:, k] = e[:, k] - A @ coef
    ws = np.arange(1, 9)
    var = [np.nanmean((r[w:] - r[:-w]) ** 2) for w in ws]
    (slope, _), cov = np.polyfit(ws, var, 1, cov=True)
    # on the real data the slope is not distinguishable from 0: return its one-sigma upper bound
    return float(np.sqrt(max(slope, 0.0) + np.sqrt(cov[0, 0])))


def closed_loop_spread(err: np.ndarray, first_layer: int = 30) -> float:
    """Mean within-layer std of the height error, seam segments left out."""
    return float(np.nanmean(np.nanstd(err[first_layer:, 2:-2], axis=1)))


def tune_noise_by_simulation(params: PlantParams, runs: list[RealRun], bead_max_mm: float, dh_mean: float,
                             out=print) -> tuple[PlantParams, dict]:
    """Scales the measurement noise and picks the bead noise so the simulated closed-loop builds
    have the real builds' within-layer spread (the estimators above assume an open loop; in closed
    loop the controller feeds the noise back into the part)."""
    from arcloop.experiments.paper_cases import run_case

    real = {r.short: closed_loop_spread(r.error) for r in runs if r.short in ("CC", "CH")}
    if not real:
        return params, {}
    m0 = params.measurement
    best = None
    for bead_mm in np.linspace(0.0, bead_max_mm, 4):
        for scale in (0.4, 0.55, 0.7, 0.85, 1.0):
            m = dataclasses.replace(m0, layer_sigma_mm=m0.layer_sigma_mm * scale,
                                    smooth_sigma_mm=m0.smooth_sigma_mm * scale, white_sigma_mm=m0.white_sigma_mm * scale)
            p = dataclasses.replace(params, measurement=m, bead_noise_log_sigma=float(bead_mm / dh_mean),
                                    samples_per_segment=4)
            sim = {c: closed_loop_spread(run_case(c, layers=105, params=p, seed=1).measured_error_mm) for c in real}
            cost = sum((sim[c] - real[c]) ** 2 for c in real)
            if best is None or cost < best[0]:
                best = (cost, bead_mm, scale, sim)
    _, bead_mm, scale, sim = best
    m = dataclasses.replace(m0, layer_sigma_mm=m0.layer_sigma_mm * scale, smooth_sigma_mm=m0.smooth_sigma_mm * scale,
                            white_sigma_mm=m0.white_sigma_mm * scale)
    out(f"noise by simulation: measurement noise x{scale:.2f}, bead noise {bead_mm:.3f} mm; closed-loop spread "
        + ", ".join(f"{c} twin {sim[c]:.3f} real {real[c]:.3f} mm" for c in real))
    return (dataclasses.replace(params, measurement=m, bead_noise_log_sigma=float(bead_mm / dh_mean)),
            {"measurement_scale": scale, "bead_mm": float(bead_mm), "spread_twin": sim, "spread_real": real})


def per_layer_rmse(err: np.ndarray) -> np.ndarray:
    return np.sqrt(np.nanmean(err ** 2, axis=1))


def calibrate(data_dir: str | Path, base: PlantParams | None = None, window: int = 15,
              cross_validate: bool = True, max_nfev: int = 400, out=print,
              hotness_law: str | None = None) -> tuple[PlantParams, dict]:
    """The whole calibration; prints fit quality and the cross-validation with ``out``."""
    data_dir = Path(data_dir)
    base = base or PlantParams()
    if hotness_law is not None:
        base = dataclasses.replace(base, hotness_law=hotness_law)
    runs = read_runs(data_dir)
    dh_nom = nominal_increment(runs)
    report: dict = {"data": str(data_dir)}
    cal = data_dir / "cold_calibration.csv"
    if cal.is_file():
        c = fit_cold_calibration(cal)
        report["cold_calibration"] = c
        out(f"cold calibration ({c['pairs']} pairs, Theil-Sen): a={c['a']:.4f} b={c['b']:.4f} "
            f"(published a={COLD.a} b={COLD.b}); robust sigma {c['robust_sigma_log']:.3f} in ln h, "
            f"{c['outliers']} outlier(s)")
    noise, bead_mm, per_run = estimate_measurement_noise(runs)
    out(f"measurement noise: layer offset {noise.layer_sigma_mm:.3f} mm, along path {noise.smooth_sigma_mm:.3f} mm "
        f"(corr {noise.smooth_corr_segments:.1f} segments), white {noise.white_sigma_mm:.3f} mm; "
        f"bead-to-bead (open-loop random walk, 1-sigma upper bound) {bead_mm:.3f} mm per layer")
    for k, v in per_run.items():
        out(f"  {k}: total {v['total_mm']:.3f} mm, layer offset {v['layer_offset_mm']:.3f} mm, "
            f"lag-1 correlation along the path {v['path_lag1_corr']:.2f}")
    bead_log = float(bead_mm / np.mean(dh_nom))
    base = dataclasses.replace(base, measurement=noise, bead_noise_log_sigma=bead_log)
    params, info = fit_plant(runs, dh_nom, base, window=window, max_nfev=max_nfev)
    out(f"fit on {info['runs']}: windowed replay ({window} layers) residual RMS {info['cost_rms_mm']:.3f} mm "
        f"after {info['nfev']} evaluations")
    for name in ("tau_s", "hot_energy_j", "initial_energy_j", "speed_exponent_offset", "direction_log_gain",
                 "start_deficit", "stop_excess", "reflow", "standoff_loss_per_mm", "bead_noise_log_sigma"):
        out(f"  {name} = {getattr(params, name):.4g}")
    out(f"  measurement lag {params.measurement.lag_mm:.2f} mm; bias at arc start {params.measurement.start_bias_mm:.3f} mm, "
        f"at arc stop {params.measurement.stop_bias_mm:.3f} mm")
    for r in runs:
        w = replay_hotness(params, r, dh_nom)
        arc_s = float(np.median(np.sum(SEGMENT_LENGTH_MM / r.speed[1:], axis=1)))
        out(f"  {r.short}: hotness w after layer 5 {w[4]:.2f}, 20 {w[19]:.2f}, {r.layers} {w[-1]:.2f} "
            f"(0 = cold model, 1 = hot model); steady state of heat in and out at its median layer "
            f"({arc_s:.0f} s arc, {INTERLAYER_S:.0f} s between layers) {steady_hotness(params, arc_s, INTERLAYER_S):.2f}")
    report["fit"] = info
    params, report["noise_by_simulation"] = tune_noise_by_simulation(params, runs, bead_mm, float(np.mean(dh_nom)),
                                                                     out)
    report["quality"] = fit_quality(params, runs, dh_nom, window, out)
    if cross_validate:
        report["cross_validation"] = cross_validation(runs, dh_nom, base, window, max_nfev, out)
    params = dataclasses.replace(params, fit=_plain(report))
    return params, report


def fit_quality(params: PlantParams, runs: list[RealRun], dh_nom: np.ndarray, window: int, out=print) -> dict:
    """Per-layer mean increment and spread, real vs the plant's replay, in blocks of layers."""
    q: dict = {}
    blocks = [(2, 10), (11, 30), (31, 60), (61, 105)]
    out("fit quality (replay of the real speeds; mean increment and spread across segments, mm):")
    out(f"  {'run':4s} {'layers':8s} {'real inc':>9s} {'twin inc':>9s} {'real spread':>12s} {'twin spread':>12s}")
    for r in runs:
        e_w, dh_w = replay(params, r, dh_nom, window=window, increments=True)
        e_free = replay(params, r, dh_nom, window=None)
        # per-layer mean increment: real from the measured height errors, twin from its deposits
        inc_real = np.nanmean(np.diff(r.error, axis=0), axis=1) + dh_nom.mean()
        inc_twin = np.nanmean(dh_w[1:], axis=1)
        rows = []
        for lo, hi in blocks:
            sl = slice(lo - 1, hi)
            ir, it = float(np.nanmean(inc_real[lo - 2:hi - 1])), float(np.nanmean(inc_twin[lo - 2:hi - 1]))
            sr, st = float(np.nanmean(np.nanstd(r.error[sl], axis=1))), float(np.nanmean(np.nanstd(e_w[sl], axis=1)))
            rows.append({"layers": f"{lo}-{hi}", "real_increment_mm": ir, "twin_increment_mm": it,
                         "real_spread_mm": sr, "twin_spread_mm": st})
            out(f"  {r.short:4s} {lo:3d}-{hi:<4d} {ir:9.3f} {it:9.3f} {sr:12.3f} {st:12.3f}")
        rm_real, rm_free = per_layer_rmse(r.error), per_layer_rmse(e_free)
        q[r.short] = {"blocks": rows, "windowed_rms_mm": float(np.sqrt(np.nanmean((e_w - r.error)[1:] ** 2))),
                      "free_replay_final_rmse_mm": float(rm_free[-1]), "real_final_rmse_mm": float(rm_real[-1])}
        out(f"  {r.short}: windowed replay error RMS {q[r.short]['windowed_rms_mm']:.3f} mm; free replay of all "
            f"{r.layers} layers: final RMS error {rm_free[-1]:.2f} mm (real {rm_real[-1]:.2f} mm)")
    return q


def cross_validation(runs: list[RealRun], dh_nom: np.ndarray, base: PlantParams, window: int, max_nfev: int,
                     out=print) -> dict:
    """Fit on two builds, predict the third's per-layer RMS error curve (free replay of its speeds,
    and a simulated build of its case with the controller in the loop)."""
    from arcloop.experiments.paper_cases import CASES_OF_RUN, run_case

    cv: dict = {}
    show = [10, 25, 50, 75, 105]
    out("cross-validation: fit on two builds, predict the third's per-layer RMS error (mm)")
    for held in runs:
        train = [r for r in runs if r is not held]
        p, info = fit_plant(train, dh_nom, base, window=window, max_nfev=max_nfev)
        # the bead bound comes from the open-loop build; without it in the training set, a prior of 0.2 mm
        bead_max = bead_random_walk(train) if any(r.short == "OH" for r in train) else 0.2
        p, _ = tune_noise_by_simulation(p, train, bead_max, float(np.mean(dh_nom)), out=lambda *_: None)
        real = per_layer_rmse(held.error)
        free = per_layer_rmse(replay(p, held, dh_nom, window=None))
        m = p.measurement
        free_with_noise = np.sqrt(free ** 2 + m.layer_sigma_mm ** 2 + m.smooth_sigma_mm ** 2 + m.white_sigma_mm ** 2)
        sims = [run_case(CASES_OF_RUN[held.short], layers=held.layers, params=p, seed=s).rmse_mm for s in range(3)]
        sim = np.mean(np.array(sims), axis=0)
        nl = min(sim.size, real.size)
        rms_free = float(np.sqrt(np.nanmean((free_with_noise - real) ** 2)))
        rms_sim = float(np.sqrt(np.nanmean((sim[:nl] - real[:nl]) ** 2)))
        cv[held.short] = {"trained_on": info["runs"], "layers": show,
                          "real": [float(real[i - 1]) for i in show],
                          "replay": [float(free_with_noise[i - 1]) for i in show],
                          "simulated_build": [float(sim[i - 1]) for i in show],
                          "curve_rms_diff_replay_mm": rms_free, "curve_rms_diff_sim_mm": rms_sim}
        out(f"  held out {held.short} (fit on {'+'.join(info['runs'])}):")
        out("    layer      " + " ".join(f"{i:7d}" for i in show))
        out("    real       " + " ".join(f"{real[i - 1]:7.2f}" for i in show))
        out("    replay     " + " ".join(f"{free_with_noise[i - 1]:7.2f}" for i in show)
            + f"   curve RMS diff {rms_free:.2f}")
        out("    sim. build " + " ".join(f"{sim[i - 1]:7.2f}" for i in show) + f"   curve RMS diff {rms_sim:.2f}")
    return cv


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x
