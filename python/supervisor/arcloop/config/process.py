"""Process models in YAML (``config/process/*.yaml``): the speed -> bead height model at one feed rate.

A file names the wire and feed rate, the model ``ln dh = a ln v + b`` (docs/process.md, control law),
the torch speed bounds the optimiser and planner may use, and where the numbers come from.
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
