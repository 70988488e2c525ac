"""What a controller sees of the build (the measured layers so far) and what it answers (a request).

A controller keeps no state of its own between layers: it is rebuilt from the build store's
layers every time (:class:`LayerData`), so a resumed build steers exactly as an uninterrupted one.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from arcloop.loop.control_law import LayerTargets

CONTROLLERS = ("lab", "arcloop")


@dataclass(frozen=True)
class LayerData:
    """One finished layer as the store holds it (per segment, path order)."""

    layer: int
    direction: int              #: +1 segment 0 first, -1 the reverse
    is_base: bool
    v_mm_s: np.ndarray          #: commanded speeds (mm/s)
    height_mm: np.ndarray       #: measured heights (NaN = not measured)
    error_mm: np.ndarray        #: measured height minus h_d (mm)


@dataclass(frozen=True)
class Request:
    """The controller's answer for one layer: the optimiser's targets and the model to solve with."""

    targets: LayerTargets
    a: float                    #: model exponent of dh = exp(b) v^a the optimiser uses
    b: float                    #: model intercept (ln mm at 1 mm/s)
    beta: float                 #: smoothness weight ((mm/s)^-2)
    info: dict[str, Any] = field(default_factory=dict)   #: what the controller did (recorded with the layer)
    goal_mm: np.ndarray | None = None   #: the increment asked of the part (None: targets.dh_target_mm)


class LayerController(Protocol):
    name: str

    def request(self, i: int, pl: dict, history: Sequence[LayerData]) -> Request: ...


def make_controller(name: str, a: float, b: float, beta: float, /, **params: Any) -> LayerController:
    """The controller called ``name`` (one of :data:`CONTROLLERS`) on the process model (a, b)."""
    if name == "lab":
        from arcloop.control.lab import LabController

        return LabController(a, b, beta)
    if name == "arcloop":
        from arcloop.control.arcloop_law import ArcloopController, ArcloopGains

        return ArcloopController(a, b, beta, ArcloopGains(**params))
    raise ValueError(f"controller: expected one of {CONTROLLERS}, got {name!r}")


def controller_params(settings: Any) -> dict[str, Any]:
    """The named controller's parameters that come from the loop's settings (``LoopSettings``)."""
    if settings.controller == "arcloop":
        return {"seam_bias_start_mm": float(settings.seam_bias_start_mm),
                "seam_bias_stop_mm": float(settings.seam_bias_stop_mm)}
    return {}


def history_from_store(store: Any, plan_layer: Callable[[int], dict], upto: int) -> list[LayerData]:
    """Layers 0..upto-1 that have measured heights, from the build store and the plan."""
    out: list[LayerData] = []
    for j, v_cmd, height, error in store.measured_layers(upto):
        pl = plan_layer(j)
        # copies: the store keeps what it read (BuildStore.measured_layers), a controller may change its own
        out.append(LayerData(j, int(pl["direction"]), bool(pl.get("is_base", False)), np.array(v_cmd, float),
                             np.array(height, float), np.array(error, float)))
    return out
