"""Process models in YAML (``config/process/*.yaml``): the speed -> bead height model at one feed rate.

A file names the wire and feed rate, the model ``ln dh = a ln v + b`` (docs/process.md, control law),
the torch speed bounds the optimiser and planner may use, where the numbers come from, and the
``sequence:`` of every layer job (approach height and speed, the interpass pause).
``arcloop fit CSV --out PROC.yaml`` writes one from calibration pairs.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import yaml

from arcloop.util import atomic
from arcloop.config import schema
from arcloop.config.schema import ConfigError, field
from arcloop.dx200 import constants as dx


INTERPASS_RULES = ("fixed", "ir")


@dataclass
class InterpassConfig:
    """The pause between layers (the lead's sequencer waits for the IR rule; the writer writes the dwell)."""

    rule: str = field("fixed", doc="How the next layer waits for the part: fixed (only dwell_s, in the job) or ir "
                                   "(the supervisor also waits until the IR camera's reading of the part is below "
                                   "ir_threshold_counts before it starts the layer).", choices=INTERPASS_RULES)
    dwell_s: float = field(0.0, doc="Pause at the approach pose before every layer but the first, written as the "
                                    "layer job's TIMER (s); 0: none, as the hot model's part was built with no "
                                    "cooling pause. With rule ir it comes on top of the IR wait.", min=0.0)
    ir_threshold_counts: float | None = field(None, doc="rule ir: start the layer once the IR reading of the part "
                                                        "is below this (raw camera counts); required for rule ir.")
    ir_check_s: float = field(5.0, doc="rule ir: time between two IR readings while waiting (s).")
    ir_max_wait_s: float = field(600.0, doc="rule ir: longest wait for the part to cool below the threshold (s); "
                                            "then the build pauses.")

    def validate(self) -> None:
        for key in ("ir_check_s", "ir_max_wait_s"):
            v = getattr(self, key)
            if not v > 0:
                raise ConfigError(f"{key}: must be a positive time (s), got {v!r}")
        if self.ir_threshold_counts is not None and not self.ir_threshold_counts > 0:
            raise ConfigError(f"ir_threshold_counts: must be positive (raw counts), got {self.ir_threshold_counts!r}")
        if self.rule == "ir":
            if self.ir_threshold_counts is None:
                raise ConfigError("ir_threshold_counts: required for rule ir (the IR reading the part must fall "
                                  "below before the next layer, raw counts)")
            if self.ir_check_s > self.ir_max_wait_s:
                raise ConfigError(f"ir_check_s: {self.ir_check_s:g} s is longer than ir_max_wait_s = "
                                  f"{self.ir_max_wait_s:g} s: not one reading would be taken")


@dataclass
class SequenceConfig:
    """The moves around each layer's weld: approach from above, arc on, weld, arc off, retract."""

    approach_height_mm: float = field(30.0, doc="The torch starts and ends each layer this far above its first and "
                                                "last point along the torch axis, away from the work (mm).")
    approach_speed_mm_s: float = field(20.0, doc="Speed of the MOVL down from the approach pose to the first point "
                                                 "and up from the last point to the retract pose (mm/s, arc off).")
    interpass: InterpassConfig = field(default_factory=InterpassConfig, doc="The pause between layers.")

    def validate(self) -> None:
        if not self.approach_height_mm > 0:
            raise ConfigError(f"approach_height_mm: must be positive (mm above the work), got {self.approach_height_mm!r}")
        lo, hi = dx.SPEED_RESOLUTION_MM_S, dx.V_MAX_MM_S
        if not lo <= self.approach_speed_mm_s <= hi:
            raise ConfigError(f"approach_speed_mm_s: {self.approach_speed_mm_s!r} mm/s is outside the controller's "
                              f"V= range {lo:g}..{hi:g} mm/s")


@dataclass
class SeamBiasConfig:
    """What the IR measurement gets wrong on the arc start/stop seam: measured minus true height."""

    arc_start_mm: float = field(0.0, doc="Bias of the height read on the layer's first segment in travel order (the "
                                         "arc start): measured minus true (mm).", min=-10.0, max=10.0)
    arc_stop_mm: float = field(0.0, doc="Bias of the height read on the layer's last segment in travel order (the arc "
                                        "stop, the crater): measured minus true (mm).", min=-10.0, max=10.0)
    source: str = field("", doc="Where the figures come from (a scan of a finished part against its IR heights, a fit).")


@dataclass
class ProcessConfig:
    name: str = field(doc="Name of the process model (e.g. er4043_160ipm_hot).")
    a: float = field(doc="Exponent a of dh = exp(b) v^a (dimensionless, must be negative).", max=-1e-9)
    b: float = field(doc="Intercept b of ln dh = a ln v + b (ln mm at v = 1 mm/s).")
    v_min_mm_s: float = field(doc="Lowest torch speed the planner and optimiser may command (mm/s).", min=0.1)
    v_max_mm_s: float = field(doc="Highest torch speed the planner and optimiser may command (mm/s).", min=0.1)
    wire: str = field("ER4043", doc="Wire alloy.")
    feed_ipm: float = field(160.0, doc="Wire feed rate the model holds for (inch/min).", min=1.0)
    beta: float | None = field(None, doc="Smoothness weight of the speed profile ((mm/s)^-2) for this process; "
                                         "default 0.11, the lab's (the loop's settings: arcloop.loop.settings).",
                               min=0.0)
    source: str = field("", doc="Where the model comes from (data file, fit, lab).")
    a_stderr: float | None = field(None, doc="Standard error of a from the fit, if known.")
    b_stderr: float | None = field(None, doc="Standard error of b from the fit, if known.")
    r2: float | None = field(None, doc="R^2 of the fit in log space, if known.")
    n_used: int | None = field(None, doc="Calibration pairs used by the fit, if known.")
    outliers: list[int] = field(default_factory=list, doc="0-based data rows the fit rejected.")
    sequence: SequenceConfig = field(default_factory=SequenceConfig,
                                     doc="Approach / retract moves and the pause between layers.")
    seam_bias: SeamBiasConfig = field(default_factory=SeamBiasConfig,
                                      doc="The IR measurement's bias on the arc start/stop seam; arcloop's controller "
                                          "takes it out of the measured heights (docs/control.md).")

    def validate(self) -> None:
        if self.v_max_mm_s <= self.v_min_mm_s:
            raise ConfigError(f"v_max_mm_s: {self.v_max_mm_s} mm/s must be above v_min_mm_s = {self.v_min_mm_s} mm/s")

    def model(self):
        """The C++ ``arcloop.core.SpeedHeightModel`` of this process."""
        from arcloop import core

        return core.SpeedHeightModel(self.a, self.b)

    def height_bounds(self) -> tuple[float, float]:
        """(dh_min, dh_max) in mm that the speed bounds map to."""
        return tuple(self.model().height_bounds(self.v_min_mm_s, self.v_max_mm_s))  # type: ignore[return-value]


def load_process(path: str | Path) -> ProcessConfig:
    """Loads and validates a process YAML; errors name the file and key."""
    return schema.load(ProcessConfig, path)


def write_yaml_atomic(path: str | Path, data: dict, header: str = "") -> None:
    """Writes a YAML file through a temp file, fsync and rename (never half-written)."""
    atomic.write_text(path, header + yaml.safe_dump(data, sort_keys=False))


def save_process(cfg: ProcessConfig, path: str | Path) -> None:
    data = {k: v for k, v in dataclasses.asdict(cfg).items() if v is not None and v != []}
    write_yaml_atomic(path, data, "# Process model written by `arcloop fit`; see docs/planner.md.\n")
