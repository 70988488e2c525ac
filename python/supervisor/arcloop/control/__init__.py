"""The layer-to-layer controllers (docs/control.md): how the next layer's speed request is made.

``lab`` is the study's law (:mod:`arcloop.loop.control_law`: fixed model, unity gain on the last
error); ``arcloop`` (:mod:`arcloop.control.arcloop_law`) adds a global model learnt online
(:mod:`arcloop.control.rls`) and a per-segment, per-direction learned correction across layers
(:mod:`arcloop.control.ilc`). Both end in the same ``speed/plan`` request, solved by the daemon and
certified by the sequencer; neither touches the job writer or its validation.
"""
from __future__ import annotations

from arcloop.control.base import CONTROLLERS, LayerController, LayerData, Request, controller_params, make_controller

__all__ = ["CONTROLLERS", "LayerController", "LayerData", "Request", "controller_params", "make_controller"]
