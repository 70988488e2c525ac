"""The Python side of the Zenoh backbone: a session from the cell config, and JSON queries.

Keys are built by ``arcloop.bus.keys.Keys`` (the C++ key builder).
"""
from __future__ import annotations

import json
from typing import Any

from arcloop.config.cell import CellConfig, ZenohConfig


def reconnect_policy(retry_max_ms: int) -> dict:
    """Retry a lost or not-yet-listening endpoint quickly (a restarted daemon is back in ms)."""
    return {"period_init_ms": 50, "period_max_ms": retry_max_ms, "period_increase_factor": 1.5}


def zenoh_config(z: ZenohConfig) -> Any:
    """A ``zenoh.Config`` for the ``zenoh:`` section (the C++ bus builds the same)."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(z.mode))
    conf.insert_json5("listen/endpoints", json.dumps(z.listen))
    conf.insert_json5("connect/endpoints", json.dumps(z.connect))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(z.multicast_scouting))
    conf.insert_json5("connect/retry", json.dumps(reconnect_policy(z.retry_max_ms)))
    return conf


def open_session(cfg: CellConfig | ZenohConfig) -> Any:
    """Opens a Zenoh session from a cell config (or its zenoh section). Close it yourself."""
    import zenoh

    z = cfg.zenoh if isinstance(cfg, CellConfig) else cfg
    return zenoh.open(zenoh_config(z))


def get_json(session: Any, selector: str, payload: Any = None, timeout_s: float = 5.0) -> list[dict]:
    """Queries ``selector`` and returns the JSON replies (errors raise RuntimeError)."""
    kwargs: dict[str, Any] = {"timeout": timeout_s}
    if payload is not None:
        kwargs["payload"] = payload if isinstance(payload, (bytes, str)) else json.dumps(payload)
    out = []
    for reply in session.get(selector, **kwargs):
        if reply.ok is None:
            err = reply.err.payload.to_bytes().decode(errors="replace")
            if err == "Timeout":
                continue
            raise RuntimeError(f"{selector}: error reply: {err}")
        out.append(json.loads(reply.ok.payload.to_bytes()))
    return out
