"""The loop's settings: one object, one precedence (defaults < process YAML < command line).

The process YAML (``config/process/*.yaml``) carries the torch speed bounds the model holds for
(``v_min_mm_s``, ``v_max_mm_s``) and may carry ``beta``; the command line (``arcloop build --beta
--v-min --v-max``) overrides either. The resolved settings are recorded in the build store, so a
resumed build runs with the settings it started with.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from arcloop.config import schema
from arcloop.config.process import ProcessConfig
from arcloop.config.schema import ConfigError, field

#: the lab's smoothness weight (docs/process.md, control law: beta = 1 / dv_max^2, 0.11 in the closed-loop runs)
DEFAULT_BETA = 0.11


@dataclass
class LoopSettings:
    """How each layer's speeds are chosen and when the build pauses instead of guessing."""

    a: float = field(doc="Process model exponent a of dh = exp(b) v^a (from the process YAML).", max=-1e-9)
    b: float = field(doc="Process model intercept b (ln mm at 1 mm/s, from the process YAML).")
    mode: str = field("closed", doc="closed: correct each layer from the last one's measured heights; open: "
                                    "nominal speeds only.", choices=("open", "closed"))
    controller: str = field("arcloop", doc="closed loop: lab (the study's law: fixed model, unity gain) or arcloop "
                                           "(the learning controller, docs/control.md).", choices=("lab", "arcloop"))
    interpass_wait_s: float = field(60.0, doc="controller arcloop: wait on the controller before every layer but the "
                                              "first, so the part cools (s; docs/control.md). lab: not used.", min=0.0)
    seam_bias_start_mm: float = field(0.0, doc="controller arcloop: the measurement's bias on the arc start segment, "
                                               "taken out of the measured heights (mm; the process YAML's seam_bias).")
    seam_bias_stop_mm: float = field(0.0, doc="controller arcloop: the same on the arc stop segment (mm).")
    v_min_mm_s: float = field(3.0, doc="Slowest torch speed the optimiser may command (mm/s).", min=0.1)
    v_max_mm_s: float = field(17.0, doc="Fastest torch speed the optimiser may command (mm/s).", min=0.1)
    beta: float = field(DEFAULT_BETA, doc="Smoothness weight of the speed profile (1/dv_max^2, (mm/s)^-2).", min=0.0)
    missing_fraction_max: float = field(0.25, doc="Pause when more of a layer's segments than this have no height.",
                                        min=0.0, max=1.0)
    ray_miss_max_mm: float = field(5.0, doc="Pause when a layer's camera rays miss the torch axis by more than this, "
                                            "median (mm; the daemon's quality_median_mm): the camera's calibration "
                                            "is off, docs/flame.md).", min=0.1)
    job_timeout_s: float = field(600.0, doc="Wall time allowed for one layer's job (s).", min=0.1)
    heights_timeout_s: float = field(30.0, doc="Wall time to wait for a layer's heights after its job (s).", min=0.0)
    pause_on_standoff: bool = field(True, doc="Pause past the stand-off limit (False: record it and go on, as the "
                                              "real open-loop run did).")

    def validate(self) -> None:
        for name in ("a", "b", "interpass_wait_s", "seam_bias_start_mm", "seam_bias_stop_mm", "v_min_mm_s", "v_max_mm_s", "beta", "missing_fraction_max",
                     "ray_miss_max_mm", "job_timeout_s",
                     "heights_timeout_s"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{name}: must be a finite number, got {getattr(self, name)}")
        if self.v_max_mm_s <= self.v_min_mm_s:
            raise ConfigError(f"v_max_mm_s: {self.v_max_mm_s} mm/s must be above v_min_mm_s = {self.v_min_mm_s} mm/s")

    @classmethod
    def resolve(cls, process: ProcessConfig, overrides: dict[str, Any] | None = None,
                source: str = "<loop settings>") -> "LoopSettings":
        """Defaults, then the process YAML's model, bounds and beta, then ``overrides`` (None = not given)."""
        data: dict[str, Any] = {"a": process.a, "b": process.b, "v_min_mm_s": process.v_min_mm_s,
                                "v_max_mm_s": process.v_max_mm_s,
                                "seam_bias_start_mm": process.seam_bias.arc_start_mm,
                                "seam_bias_stop_mm": process.seam_bias.arc_stop_mm}
        if process.beta is not None:
            data["beta"] = process.beta
        data.update({k: v for k, v in (overrides or {}).items() if v is not None})
        return schema.from_mapping(cls, data, source)
