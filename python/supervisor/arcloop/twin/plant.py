"""The twin's deposition plant: the part's surface along the path and a lumped thermal state.

Units: mm, mm/s, s, J, W. Heights are along the layer's local build direction in the
"flattened" part frame (the frame the camera heights are reported in): height 0 is the top of
the base layer, the plan's layer ``i`` is at ``h_d[i]``.

What the plant models (parameters in :class:`PlantParams`, fitted by ``arcloop twin calibrate``
into ``config/twin/plant.yaml``):

- Deposition per unit path length from the torch speed ``v`` and the part's hotness
  ``w`` in [0, 1]: ``ln dh = (1-w)(a_c ln v + b_c) + w (a_h ln v + b_h) + c_v ln(v/v_ref)``.
  With ``w = 0`` and ``c_v = 0`` this is the published cold model, with ``w = 1`` the hot
  model (the limits); ``c_v`` is the fitted deviation of the real tube from the coupons.
- Hotness from a lumped thermal energy ``theta`` (J above ambient): it rises with the arc
  power while the arc is on and decays with time constant ``tau_s`` (Newton cooling, exact
  for piecewise-constant power); ``w = theta / hot_energy_j`` (``hotness_law: linear``, no cap:
  heat in and out balance at ``theta <= arc_power_w * tau_s``) or ``w = 1 - exp(-theta / hot_energy_j)``
  (``saturating``: the hot model is the limit of a part at its hottest steady state).
- Arc-start deficit and arc-stop excess near the ends of the layer (in travel order),
  a small direction dependence, bead-to-bead noise (log-normal, correlated along the path),
  weld-pool reflow (a diffusion of the surface along the path after each layer), and a
  deposition loss with the torch-to-work distance (CTWD) when the surface is below the plan.
- The wire feed: the bead height scales with ``(feed / feed_ref_ipm) ** feed_exponent`` at a
  given speed and hotness (an assumption: the real builds ran one feed, 160 ipm; exponent 1 is
  a constant bead width with the wire's volume conserved). The twin deposits the base layer at
  its own (higher) feed with it.
- A layer the arc burnt on only in part (a hold, an alarm, an emergency stop mid-layer) deposits
  only that stretch, in travel order (``welded_from_mm`` / ``welded_length_mm``).
- A layer whose CTWD exceeds ``standoff_limit_mm`` is flagged (the real open-loop run left
  the shielding gas and oxidised).
- Measurement noise of the flame heights: a per-layer offset, a component correlated along
  the path, white noise, a bias at the arc start/stop segments and a lag along the travel
  direction (the height read for a segment is the surface a little behind the torch), as estimated from the real runs' height errors.

State (``save``/``load``, npz written atomically) is the surface at every sample of the path,
the heights after every layer, the thermal energy, the clock and the random generator, so a
resumed build continues the same part.
"""
from __future__ import annotations

import io
import json
import logging
import math
from dataclasses import asdict, dataclass, field as dc_field
from pathlib import Path

import numpy as np

from arcloop.util.atomic import write_bytes as write_atomic

from arcloop.config import schema
from arcloop.config.schema import ConfigError, field

log = logging.getLogger("arcloop.twin.plant")

COLD_A, COLD_B = -0.4619, 1.647
HOT_A, HOT_B = -0.3700, 1.215


@dataclass
class PowerLaw:
    """Bead height ``dh = exp(b) * v^a`` (mm, v in mm/s), a < 0."""

    a: float
    b: float

    def dh(self, v: np.ndarray | float) -> np.ndarray:
        return np.exp(self.b) * np.asarray(v, dtype=float) ** self.a

    def speed(self, dh: np.ndarray | float) -> np.ndarray:
        return np.exp((np.log(np.asarray(dh, dtype=float)) - self.b) / self.a)


COLD = PowerLaw(COLD_A, COLD_B)
HOT = PowerLaw(HOT_A, HOT_B)


@dataclass
class MeasurementNoise:
    layer_sigma_mm: float = field(0.2, doc="Std of a per-layer offset common to all segments (mm).", min=0.0)
    smooth_sigma_mm: float = field(0.2, doc="Std of the component correlated along the path (mm).", min=0.0)
    smooth_corr_segments: float = field(6.0, doc="Correlation length of that component (segments).", min=0.0)
    white_sigma_mm: float = field(0.08, doc="Std of independent per-segment noise (mm).", min=0.0)
    start_bias_mm: float = field(0.0, doc="Bias of the height read on the layer's first segment (arc start) (mm).")
    stop_bias_mm: float = field(0.0, doc="Bias of the height read on the layer's last segment (arc stop) (mm).")
    lag_mm: float = field(0.0, doc="The height read for a segment is the surface this far behind the torch along "
                                   "the travel direction (flame offset and job-line timing) (mm).")


@dataclass
class PlantParams:
    """Parameters of the deposition plant (``config/twin/plant.yaml``)."""

    cold_a: float = field(COLD_A, doc="Cold model exponent a (ln dh = a ln v + b), the w=0 limit.")
    cold_b: float = field(COLD_B, doc="Cold model intercept b.")
    hot_a: float = field(HOT_A, doc="Hot model exponent a, the w=1 limit.")
    hot_b: float = field(HOT_B, doc="Hot model intercept b.")
    arc_power_w: float = field(1000.0, doc="Arc power into the part while the arc is on (W).", min=0.0)
    tau_s: float = field(600.0, doc="Thermal time constant of the part (s).", min=1e-3)
    hot_energy_j: float = field(3.0e5, doc="Thermal energy at which the part is as hot as the hot model's "
                                "(w = theta / hot_energy_j = 1) (J).", min=1e-3)
    hotness_law: str = field("linear", doc="How the thermal energy gives the hotness w: 'linear' w = theta / "
                             "hot_energy_j (no cap: the heat balance bounds theta at arc_power_w * tau_s, so w at "
                             "arc_power_w * tau_s / hot_energy_j); 'saturating' w = 1 - exp(-theta / hot_energy_j) "
                             "(the hot model is the deposit of a part at its hottest steady state, w -> 1).",
                             choices=("linear", "saturating"))
    hotness_max: float | None = field(None, doc="Legacy hand cap of w (earlier fits wrote 3.0; it never bound: the "
                                      "heat balance stops w below it). None: no cap. The calibration no longer "
                                      "writes it.", min=0.0)
    initial_energy_j: float = field(0.0, doc="Thermal energy before the first layer (J above ambient).", min=0.0)
    speed_exponent_offset: float = field(0.0, doc="c_v: the real part's exponent minus the models' (0 on coupons).")
    speed_ref_mm_s: float = field(6.0, doc="Speed where the c_v correction is 1 (mm/s).", min=1e-3)
    direction_log_gain: float = field(0.0, doc="ln(dh) added on forward layers and subtracted on reverse ones.")
    start_deficit: float = field(0.0, doc="Fraction of deposition lost at the arc start (0..1).", min=0.0, max=0.95)
    start_length_mm: float = field(3.0, doc="Decay length of the arc-start deficit (mm).", min=1e-3)
    stop_excess: float = field(0.0, doc="Fraction of extra deposition at the arc stop (crater fill).", min=0.0)
    stop_length_mm: float = field(3.0, doc="Decay length of the arc-stop excess (mm).", min=1e-3)
    reflow: float = field(0.0, doc="Weld-pool reflow per layer: diffusion coefficient at segment spacing (0..0.45).",
                          min=0.0, max=0.45)
    feed_exponent: float = field(1.0, doc="Bead height ~ (feed / feed_ref_ipm)^feed_exponent at a given speed and "
                                 "hotness. An assumption, not fitted (the real builds ran one feed): 1 is a "
                                 "constant bead width with the wire's volume conserved.", min=0.0)
    feed_ref_ipm: float = field(160.0, doc="Wire feed of the fitted models (the real builds' 160 ipm) (inch/min).",
                                min=1e-3)
    standoff_loss_per_mm: float = field(0.0, doc="Relative deposition loss per mm of CTWD above nominal.", min=0.0)
    standoff_nominal_mm: float = field(15.0, doc="Nominal contact-tip-to-work distance (mm).", min=0.0)
    standoff_limit_mm: float = field(25.0, doc="CTWD above which a layer is flagged (shielding gas lost) (mm).",
                                     min=0.0)
    bead_noise_log_sigma: float = field(0.05, doc="Std of the bead-to-bead log-normal deposition noise.", min=0.0)
    bead_noise_corr_mm: float = field(6.0, doc="Correlation length of the bead noise along the path (mm).", min=0.0)
    samples_per_segment: int = field(10, doc="Surface samples per segment (the plant is finer than segments).",
                                     min=1, max=200)
    measurement: MeasurementNoise = field(default_factory=MeasurementNoise,
                                          doc="Noise of the measured (flame) heights.")
    fit: dict = field(default_factory=dict, doc="Fit report written by `arcloop twin calibrate` (informative).")

    def validate(self) -> None:
        if self.cold_a >= 0 or self.hot_a >= 0:
            raise ConfigError("cold_a/hot_a: the models need a < 0 (height falls with speed)")
        if self.standoff_limit_mm <= self.standoff_nominal_mm:
            raise ConfigError("standoff_limit_mm: must be above standoff_nominal_mm")

    @property
    def cold(self) -> PowerLaw:
        return PowerLaw(self.cold_a, self.cold_b)

    @property
    def hot(self) -> PowerLaw:
        return PowerLaw(self.hot_a, self.hot_b)


def load_plant_params(path: str | Path) -> PlantParams:
    """Reads ``config/twin/plant.yaml`` (errors name the file and key)."""
    return schema.load(PlantParams, path)


def default_plant_params() -> PlantParams:
    """The calibrated parameters in the repository's ``config/twin/plant.yaml`` (defaults if absent)."""
    from arcloop.util.paths import CONFIG_DIR

    p = CONFIG_DIR / "twin" / "plant.yaml"
    return load_plant_params(p) if p.is_file() else PlantParams()


def hotness_of(p: PlantParams, theta_j: np.ndarray | float) -> np.ndarray:
    """The hotness w of a part holding ``theta_j`` (J above ambient) under ``p.hotness_law``."""
    x = np.asarray(theta_j, dtype=float) / p.hot_energy_j
    w = -np.expm1(-x) if p.hotness_law == "saturating" else x
    return w if p.hotness_max is None else np.minimum(w, p.hotness_max)


def steady_hotness(p: PlantParams, arc_s: float, dwell_s: float) -> float:
    """The hotness at the end of a layer once heat in (``arc_s`` of arc per layer) and heat out (Newton
    cooling, also over the ``dwell_s`` between layers) balance: the periodic steady state of the model."""
    a, d = np.exp(-arc_s / p.tau_s), np.exp(-dwell_s / p.tau_s)
    theta = p.arc_power_w * p.tau_s * (1 - a) / (1 - a * d)
    return float(hotness_of(p, theta))


@dataclass
class LayerResult:
    """What one deposited layer did (per segment unless noted)."""

    index: int                  # layer number (1 = first layer on the base)
    direction: int              # +1 forward (segment 0 first), -1 reverse
    height_mm: np.ndarray       # true surface height after the layer, segment mean
    dh_mm: np.ndarray           # true increment of this layer, segment mean
    ctwd_mm: np.ndarray         # contact-tip-to-work distance during the layer, segment mean
    hotness: np.ndarray         # w at each segment while it was deposited
    duration_s: float           # arc-on time of the layer
    energy_j: float             # arc energy into the part
    flagged: bool               # CTWD exceeded standoff_limit_mm somewhere
    samples_height_mm: np.ndarray = dc_field(repr=False, default=None)  # per sample
    welded_mm: float = 0.0      # path length the arc burnt on (the layer's length unless it stopped early)


@dataclass(frozen=True)
class PlantSnapshot:
    """A :class:`Plant`'s state at one moment (:meth:`Plant.snapshot`, :meth:`Plant.restore`)."""

    surface_mm: np.ndarray
    theta_j: float
    time_s: float
    history: list
    flags: list
    rng_state: str


class Plant:
    """The part being built: call :meth:`deposit_layer` per layer and :meth:`cool` for pauses.

    The path is closed and the same for every layer (``n_segments`` straight segments of
    ``segment_length_mm``); layer ``i``'s heights are along that path in segment order.
    """

    def __init__(self, params: PlantParams, n_segments: int, segment_length_mm: float | np.ndarray,
                 seed: int = 0, closed: bool = True) -> None:
        if n_segments < 2:
            raise ValueError(f"n_segments must be >= 2, got {n_segments}")
        seg_len = np.broadcast_to(np.asarray(segment_length_mm, dtype=float), (n_segments,)).copy()
        if np.any(seg_len <= 0):
            raise ValueError("segment_length_mm must be > 0")
        self.params = params
        self.n_segments = n_segments
        self.closed = closed
        self.segment_length_mm = seg_len
        self.sps = params.samples_per_segment
        self.n_samples = n_segments * self.sps
        # sample k*sps + j sits at fraction (j + 0.5)/sps of segment k
        self.sample_segment = np.repeat(np.arange(n_segments), self.sps)
        self.sample_ds = np.repeat(seg_len / self.sps, self.sps)          # path length of each sample
        self.surface_mm = np.zeros(self.n_samples)
        self.theta_j = float(params.initial_energy_j)
        self.time_s = 0.0
        self.history: list[np.ndarray] = []      # per-segment true heights after each layer
        self.flags: list[bool] = []
        self.rng = np.random.default_rng(seed)

    # ---- state --------------------------------------------------------------------------
    @property
    def layers(self) -> int:
        return len(self.history)

    @property
    def hotness(self) -> float:
        return float(hotness_of(self.params, self.theta_j))

    def hotness_after(self, seconds: float) -> float:
        """The hotness after ``seconds`` more of arc-off cooling, without changing the state (what the
        camera sees while the part cools between layers)."""
        # scalar math: the camera asks for it every frame (hotness_of's NumPy is for arrays)
        p = self.params
        x = self.theta_j * math.exp(-max(0.0, seconds) / p.tau_s) / p.hot_energy_j
        w = -math.expm1(-x) if p.hotness_law == "saturating" else x
        return w if p.hotness_max is None else min(w, p.hotness_max)

    def segment_heights(self) -> np.ndarray:
        return self.surface_mm.reshape(self.n_segments, self.sps).mean(axis=1)

    def set_surface(self, heights_mm: np.ndarray) -> None:
        """Sets the surface from per-segment heights (e.g. a measured start state)."""
        h = np.asarray(heights_mm, dtype=float)
        if h.shape != (self.n_segments,):
            raise ValueError(f"heights_mm: expected {self.n_segments} values, got shape {h.shape}")
        self.surface_mm = np.repeat(h, self.sps)

    def snapshot(self) -> PlantSnapshot:
        """The state in memory (to go back to, e.g. before a layer that was not welded to its end)."""
        return PlantSnapshot(self.surface_mm.copy(), self.theta_j, self.time_s, [h.copy() for h in self.history],
                             list(self.flags), json.dumps(self.rng.bit_generator.state))

    def restore(self, snap: PlantSnapshot) -> None:
        """Back to a :meth:`snapshot` of this plant."""
        self.surface_mm = snap.surface_mm.copy()
        self.theta_j, self.time_s = snap.theta_j, snap.time_s
        self.history = [h.copy() for h in snap.history]
        self.flags = list(snap.flags)
        self.rng.bit_generator.state = json.loads(snap.rng_state)

    def save(self, path: str | Path) -> None:
        """Writes the state (npz) atomically: temp file, fsync, rename."""
        write_atomic(path, self.to_bytes())

    def to_bytes(self) -> bytes:
        """The state as :meth:`save` writes it (npz): what :meth:`load` reads back."""
        buf = io.BytesIO()
        hist = np.array(self.history) if self.history else np.zeros((0, self.n_segments))
        np.savez(buf, surface_mm=self.surface_mm, history=hist, flags=np.array(self.flags, dtype=bool),
                 theta_j=self.theta_j, time_s=self.time_s, n_segments=self.n_segments,
                 segment_length_mm=self.segment_length_mm, closed=self.closed,
                 params=json.dumps(asdict(self.params)),
                 rng=json.dumps(self.rng.bit_generator.state))
        return buf.getvalue()

    @classmethod
    def load(cls, path: str | Path, params: PlantParams | None = None) -> "Plant":
        """Restores a saved part; ``params`` overrides the saved parameters if given."""
        with np.load(path, allow_pickle=False) as z:
            p = params or schema.from_mapping(PlantParams, json.loads(str(z["params"])), str(path))
            plant = cls(p, int(z["n_segments"]), z["segment_length_mm"], closed=bool(z["closed"]))
            if plant.n_samples != z["surface_mm"].size:
                raise ValueError(f"{path}: surface has {z['surface_mm'].size} samples, params give {plant.n_samples}")
            plant.surface_mm = z["surface_mm"].copy()
            plant.history = [row.copy() for row in z["history"]]
            plant.flags = [bool(f) for f in z["flags"]]
            plant.theta_j = float(z["theta_j"])
            plant.time_s = float(z["time_s"])
            plant.rng.bit_generator.state = json.loads(str(z["rng"]))
        return plant

    # ---- physics ------------------------------------------------------------------------
    def cool(self, seconds: float) -> None:
        """Arc off for ``seconds`` (pause, moves): the part cools."""
        if seconds < 0:
            raise ValueError("seconds must be >= 0")
        self.theta_j *= float(np.exp(-seconds / self.params.tau_s))
        self.time_s += seconds

    def deposition_log(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """ln dh of the deterministic law at speed v (mm/s) and hotness w (no part effects)."""
        p = self.params
        lv = np.log(v)
        return ((1 - w) * (p.cold_a * lv + p.cold_b) + w * (p.hot_a * lv + p.hot_b)
                + p.speed_exponent_offset * (lv - np.log(p.speed_ref_mm_s)))

    def _correlated_noise(self, sigma: float, corr: float, n: int, spacing: float) -> np.ndarray:
        if sigma <= 0:
            return np.zeros(n)
        x = self.rng.standard_normal(n)
        if corr <= 0:
            return sigma * x
        rho = float(np.exp(-spacing / corr))
        # AR(1) with unit stationary variance, run twice around a closed path to forget the start
        y = np.empty(n)
        prev = x[-1]
        s = np.sqrt(1 - rho * rho)
        for _ in range(2 if self.closed else 1):
            for i in range(n):
                prev = rho * prev + s * x[i]
                y[i] = prev
        return sigma * y

    def deposit_layer(self, speeds_mm_s: np.ndarray, direction: int, planned_surface_mm: np.ndarray | None = None,
                      noise: bool = True, *, feed_ipm: float | None = None, welded_from_mm: float = 0.0,
                      welded_length_mm: float | None = None) -> LayerResult:
        """Deposits one layer at ``speeds_mm_s`` (one per segment, in segment order).

        direction: +1 travels segment 0 -> n-1, -1 the reverse. planned_surface_mm: the
        surface height the plan expects under the torch before this layer (per segment,
        i.e. ``h_d[i-1]``); the torch follows the plan, so a surface below it raises the CTWD.
        feed_ipm: the wire feed of the layer's arc (None: ``feed_ref_ipm``); the bead height
        scales with ``(feed / feed_ref_ipm) ** feed_exponent``.
        welded_from_mm, welded_length_mm: the stretch of the path, in travel order from the
        layer's start, the arc actually burnt on (default: all of it); samples outside it get
        no deposit (a sample cut by an end gets its share), the arc start / stop effects sit at
        the stretch's ends, reflow acts only where the arc was, and the part takes the arc's
        energy only for the time it burnt.
        """
        p = self.params
        v_seg = np.asarray(speeds_mm_s, dtype=float)
        if v_seg.shape != (self.n_segments,) or not np.all(np.isfinite(v_seg)) or np.any(v_seg <= 0):
            raise ValueError(f"speeds_mm_s: expected {self.n_segments} positive speeds, got {v_seg!r}")
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        if feed_ipm is not None and not (np.isfinite(feed_ipm) and feed_ipm > 0):
            raise ValueError(f"feed_ipm: expected a positive feed (inch/min), got {feed_ipm!r}")
        v = np.repeat(v_seg, self.sps)
        order = np.arange(self.n_samples) if direction == 1 else np.arange(self.n_samples)[::-1]
        ds_t = self.sample_ds[order]
        total_len = float(self.sample_ds.sum())
        if not (np.isfinite(welded_from_mm) and (welded_length_mm is None or np.isfinite(welded_length_mm))):
            raise ValueError(f"welded_from_mm / welded_length_mm: expected finite lengths, got {welded_from_mm!r}, "
                             f"{welded_length_mm!r}")
        lo = max(0.0, float(welded_from_mm))
        hi = total_len if welded_length_mm is None else min(total_len, float(welded_length_mm))
        # share of each sample (travel order) inside the welded stretch [lo, hi)
        s0 = np.cumsum(ds_t) - ds_t
        cover_t = np.clip((np.minimum(hi, s0 + ds_t) - np.maximum(lo, s0)) / ds_t, 0.0, 1.0)
        dt_t = ds_t / v[order] * cover_t
        # time and path length from the arc start at the middle of each sample's welded part
        t_travel = np.cumsum(dt_t) - 0.5 * dt_t
        s_travel = np.cumsum(ds_t * cover_t) - 0.5 * ds_t * cover_t
        welded_len = float(np.sum(ds_t * cover_t))
        duration = float(dt_t.sum())
        # lumped thermal energy while the arc is on: theta(t) = theta0 e^-t/tau + P tau (1 - e^-t/tau)
        decay = np.exp(-t_travel / p.tau_s)
        theta_t = self.theta_j * decay + p.arc_power_w * p.tau_s * (1 - decay)
        w_travel = hotness_of(p, theta_t)
        w = np.empty(self.n_samples)
        w[order] = w_travel
        cover = np.empty(self.n_samples)
        cover[order] = cover_t
        start = np.empty(self.n_samples)
        start[order] = 1.0 - p.start_deficit * np.exp(-s_travel / p.start_length_mm)
        stop = np.empty(self.n_samples)
        stop[order] = 1.0 + p.stop_excess * np.exp(-(welded_len - s_travel) / p.stop_length_mm)
        if planned_surface_mm is None:
            excess = np.zeros(self.n_samples)
        else:
            plan = np.asarray(planned_surface_mm, dtype=float)
            if plan.shape != (self.n_segments,):
                raise ValueError(f"planned_surface_mm: expected {self.n_segments} values, got shape {plan.shape}")
            excess = np.repeat(plan, self.sps) - self.surface_mm
        ctwd = p.standoff_nominal_mm + excess
        standoff_gain = np.clip(1.0 - p.standoff_loss_per_mm * np.maximum(excess, 0.0), 0.05, 1.0)
        log_dh = self.deposition_log(v, w) + direction * p.direction_log_gain
        if feed_ipm is not None:
            log_dh = log_dh + p.feed_exponent * np.log(feed_ipm / p.feed_ref_ipm)
        if noise:
            log_dh = log_dh + self._correlated_noise(p.bead_noise_log_sigma, p.bead_noise_corr_mm,
                                                     self.n_samples, float(np.mean(self.sample_ds)))
        dh = np.exp(log_dh) * start * stop * standoff_gain * cover
        before = self.surface_mm.copy()
        h = before + dh
        if p.reflow > 0:
            # the weld pool reflows the bead where the arc was; the rest of the part stays as it is
            h = np.where(cover > 0, self._reflow(h), h)
        self.surface_mm = h
        end = float(np.exp(-duration / p.tau_s))
        self.theta_j = float(self.theta_j * end + p.arc_power_w * p.tau_s * (1 - end))
        self.time_s += duration
        seg = self.segment_heights()
        self.history.append(seg.copy())
        ctwd_seg = ctwd.reshape(self.n_segments, self.sps).mean(axis=1)
        welded_seg = cover.reshape(self.n_segments, self.sps).max(axis=1) > 0
        flagged = bool(np.any(ctwd_seg[welded_seg] > p.standoff_limit_mm))
        self.flags.append(flagged)
        if flagged:
            log.debug("layer %d: CTWD %.1f mm above the limit %.1f mm", self.layers, float(ctwd_seg.max()),
                        p.standoff_limit_mm)
        return LayerResult(
            index=self.layers, direction=direction, height_mm=seg,
            dh_mm=(h - before).reshape(self.n_segments, self.sps).mean(axis=1),
            ctwd_mm=ctwd_seg, hotness=w.reshape(self.n_segments, self.sps).mean(axis=1),
            duration_s=duration, energy_j=p.arc_power_w * duration, flagged=flagged, samples_height_mm=h.copy(),
            welded_mm=welded_len)

    def _reflow(self, h: np.ndarray) -> np.ndarray:
        """Diffusion of the surface along the path at segment spacing (explicit step, stable < 0.5)."""
        k, s = self.params.reflow, self.sps
        if self.closed:
            lap = np.roll(h, s) + np.roll(h, -s) - 2 * h
        else:
            pad = np.concatenate([np.full(s, h[0]), h, np.full(s, h[-1])])
            lap = pad[:-2 * s] + pad[2 * s:] - 2 * h
        return h + k * lap

    def lagged_heights(self, direction: int) -> np.ndarray:
        """Segment means of the surface shifted back along the travel direction by the measurement lag."""
        lag = self.params.measurement.lag_mm
        if lag == 0:
            return self.segment_heights()
        ds = float(np.mean(self.sample_ds))
        x = np.arange(self.n_samples, dtype=float) - direction * lag / ds
        if self.closed:
            src = np.interp(x, np.arange(self.n_samples + 1, dtype=float),
                            np.append(self.surface_mm, self.surface_mm[0]), period=self.n_samples + 0.0)
        else:
            src = np.interp(x, np.arange(self.n_samples, dtype=float), self.surface_mm)
        return src.reshape(self.n_segments, self.sps).mean(axis=1)

    def measurement_bias(self, direction: int) -> np.ndarray:
        """Per-segment bias of the measured heights of a layer travelled in ``direction``."""
        m = self.params.measurement
        b = np.zeros(self.n_segments)
        first, last = (0, -1) if direction == 1 else (-1, 0)
        b[first] += m.start_bias_mm
        b[last] += m.stop_bias_mm
        return b

    def measure(self, heights_mm: np.ndarray | None = None, direction: int = 1) -> np.ndarray:
        """Per-segment heights as the flame camera reports them after a layer travelled in ``direction``.

        The surface read with the measurement lag (unless ``heights_mm`` is given), plus noise
        and the arc start/stop biases."""
        m = self.params.measurement
        h = self.lagged_heights(direction) if heights_mm is None else np.asarray(heights_mm, dtype=float)
        n = self.n_segments
        noise = m.layer_sigma_mm * self.rng.standard_normal()
        noise = noise + self._correlated_noise(m.smooth_sigma_mm, m.smooth_corr_segments, n, 1.0)
        noise = noise + m.white_sigma_mm * self.rng.standard_normal(n)
        return h + noise + self.measurement_bias(direction)
