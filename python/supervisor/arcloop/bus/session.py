"""The Python side of the Zenoh backbone: a session from the cell config (mutual TLS and access
control on a tls/ cell, docs/reliability.md), and JSON queries.

Keys are built by ``arcloop.bus.keys.Keys`` (the C++ key builder).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from arcloop.bus.access import access_control
from arcloop.config.cell import CellConfig, ZenohConfig
from arcloop.config.schema import ConfigError


def reconnect_policy(retry_max_ms: int) -> dict:
    """Retry a lost or not-yet-listening endpoint quickly (a restarted daemon is back in ms)."""
    return {"period_init_ms": 50, "period_max_ms": retry_max_ms, "period_increase_factor": 1.5}


def zenoh_config_dict(z: ZenohConfig, cell: str, identity: str) -> dict[str, Any]:
    """The whole Zenoh config of a session of ``identity`` (daemon, supervisor, twin, viewer) on cell
    ``cell``: the one place it is built, for the Python sessions and the daemon (which gets it in
    ``cell_config_json``). With tls/ endpoints: mutual TLS with this identity's certificate, and on a
    session that listens the cell's access control (arcloop.bus.access). Raises ConfigError when a key
    file is missing or unreadable."""
    conf: dict[str, Any] = {
        "mode": z.mode,
        "listen": {"endpoints": list(z.listen)},
        "connect": {"endpoints": list(z.connect), "retry": reconnect_policy(z.retry_max_ms)},
        "scouting": {"multicast": {"enabled": z.multicast_scouting}},
    }
    if z.uses_tls():
        files = {}
        for key, value in z.tls.paths().items():
            path = Path(value.replace("{identity}", identity))
            if not value:
                raise ConfigError(f"zenoh.tls.{key}: required with tls/ endpoints (arcloop cell keys --out DIR)")
            try:
                with open(path, "rb") as f:
                    f.read(1)
            except OSError as e:
                raise ConfigError(f"zenoh.tls.{key}: cannot read {path} ({e.strerror or e}; arcloop cell keys "
                                  f"--out DIR makes the cell's keys)") from None
            files[key] = str(path)
        conf["transport"] = {"link": {"tls": {
            "root_ca_certificate": files["ca_certificate"],
            "listen_certificate": files["certificate"], "listen_private_key": files["private_key"],
            "connect_certificate": files["certificate"], "connect_private_key": files["private_key"],
            # Both ends show a certificate of the cell's CA (mutual TLS); a connecting peer checks that
            # the listener's certificate names the address it dialled.
            "enable_mtls": True, "verify_name_on_connect": True}}}
        if z.listen:
            conf["access_control"] = access_control(cell)
    return conf


def zenoh_config(z: ZenohConfig, cell: str = "twin", identity: str = "viewer") -> Any:
    """A ``zenoh.Config`` from :func:`zenoh_config_dict`."""
    import zenoh

    return zenoh.Config.from_json5(json.dumps(zenoh_config_dict(z, cell, identity)))


def open_session(cfg: CellConfig | ZenohConfig, identity: str = "viewer", cell: str | None = None) -> Any:
    """Opens a Zenoh session as ``identity`` (its certificate on a TLS cell; the least privilege,
    viewer, unless told) from a cell config (or its zenoh section). Close it yourself."""
    import zenoh

    if isinstance(cfg, CellConfig):
        z, cell = cfg.zenoh, cfg.cell
    else:
        z = cfg
    return zenoh.open(zenoh_config(z, cell or "twin", identity))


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
