"""The supervisor's boundary check of a layer's heights message (docs/protocol.md, ``layer/<n>/heights``).

A heights message decides the next layer's speeds, so one that does not belong to the layer just
welded is refused before anything is recorded: the sequencer pauses the layer with the reason
(docs/reliability.md). :func:`check_heights` returns that reason, or None for a message to use.
"""
from __future__ import annotations

import math
from typing import Any

#: No measured height on a part is beyond this (mm): a value past it is not a measurement.
MAX_ABS_HEIGHT_MM = 1.0e4


def _number_or_null(x: Any) -> bool:
    if x is None:
        return True
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and abs(x) <= MAX_ABS_HEIGHT_MM


def check_heights(msg: Any, layer: int, job: str | None, segments: int) -> str | None:
    """Why ``msg`` is not the heights of layer ``layer`` (job ``job``, ``segments`` segments), or None.

    Expected: a JSON object with ``layer`` equal to ``layer``, ``job`` equal to ``job`` (when known),
    ``height_mm`` a list of ``segments`` finite numbers or nulls (a missing segment), and ``count`` /
    ``spread_mm`` (when present) lists of the same length.
    """
    if not isinstance(msg, dict):
        return f"expected a JSON object, got {type(msg).__name__}"
    got_layer = msg.get("layer")
    if isinstance(got_layer, bool) or not isinstance(got_layer, int) or got_layer != layer:
        return f"'layer' is {got_layer!r}, expected {layer}"
    if job is not None and str(msg.get("job", "")).upper() != job.upper():
        return f"'job' is {msg.get('job')!r}, expected {job!r} (the armed layer's job)"
    h = msg.get("height_mm")
    if not isinstance(h, list):
        return f"'height_mm' must be a list, got {type(h).__name__}"
    if len(h) != segments:
        return f"'height_mm' has {len(h)} values, expected {segments} (the layer's segments)"
    bad = [k for k, x in enumerate(h) if not _number_or_null(x)]
    if bad:
        return (f"'height_mm'[{bad[0]}] is {h[bad[0]]!r}: expected a finite height within "
                f"+-{MAX_ABS_HEIGHT_MM:g} mm or null ({len(bad)} such values)")
    count = msg.get("count")
    if count is not None:
        if not isinstance(count, list) or len(count) != segments:
            return f"'count' must be a list of {segments} values"
        if any(isinstance(c, bool) or not isinstance(c, int) or c < 0 for c in count):
            return "'count' must hold non-negative integers"
    spread = msg.get("spread_mm")
    if spread is not None:
        if not isinstance(spread, list) or len(spread) != segments:
            return f"'spread_mm' must be a list of {segments} values"
        if not all(_number_or_null(x) for x in spread):
            return "'spread_mm' must hold finite numbers or nulls"
    for key in ("quality_median_mm", "quality_gate_mm"):
        if key in msg and not _number_or_null(msg[key]):
            return f"'{key}' must be a finite number (mm) or null, got {msg[key]!r}"
    return None
