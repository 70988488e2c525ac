"""The study's law as a controller: fixed model, unity gain on the last layer's measured error.

Exactly :func:`arcloop.loop.control_law.corrected_targets` with the process model: the request
is the one the sequencer made before controllers existed (a test holds it to that).
"""
from __future__ import annotations

from typing import Sequence

from arcloop.control.base import LayerData, Request
from arcloop.loop.control_law import corrected_targets


class LabController:
    name = "lab"

    def __init__(self, a: float, b: float, beta: float) -> None:
        self.a, self.b, self.beta = a, b, beta

    def request(self, i: int, pl: dict, history: Sequence[LayerData]) -> Request:
        prev = history[-1].error_mm if history and history[-1].layer == i - 1 else None
        return Request(corrected_targets(pl["dh_nom"], prev), self.a, self.b, self.beta, {"controller": "lab"})
