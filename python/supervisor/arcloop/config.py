"""The cell config (``config/cell.yaml``): one schema for the supervisor and the daemon.

The daemon loads its config through this module too (in its embedded interpreter), so
both sides validate the same file the same way. See README "Config" for every key
(``arcloop config schema`` prints them).
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from . import schema
from .schema import ConfigError, field

_CELL_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+$")


@dataclass
class ZenohConfig:
    mode: str = field("peer", doc="Zenoh session mode.", choices=("peer", "client", "router"))
    listen: list[str] = field(default_factory=list, doc="Endpoints to listen on, e.g. tcp/127.0.0.1:7447.")
    connect: list[str] = field(default_factory=list, doc="Endpoints to connect to (a router or a peer).")
    multicast_scouting: bool = field(False, doc="UDP multicast discovery; off for tests and isolated cells.")
    retry_max_ms: int = field(1000, doc="Longest wait between attempts to (re)connect a connect endpoint (ms); "
                              "the first retry is after 50 ms.", min=50)

    def validate(self) -> None:
        for name in ("listen", "connect"):
            for i, ep in enumerate(getattr(self, name)):
                if not _ENDPOINT.match(ep):
                    raise ConfigError(f"{name}[{i}]: expected an endpoint like tcp/HOST:PORT, got {ep!r}")
        if self.mode == "client" and not self.connect:
            raise ConfigError("connect: a client session needs at least one endpoint to connect to")


@dataclass
class ControllerConfig:
    kind: str = field("twin", doc="twin: the emulator started by the supervisor; dx200: a real controller.",
                      choices=("twin", "dx200"))
    host: str = field("127.0.0.1", doc="Controller address (FTP and port-80 commands).")
    command_port: int = field(80, doc="TCP port of the remote command server (HOSTCTRL_REQUEST).", min=0, max=65535)
    ftp_port: int = field(21, doc="FTP port for job upload.", min=0, max=65535)
    ftp_user: str = field("ftp", doc="FTP user.")
    ftp_password: str = field("", doc="FTP password.")
    state_host: str = field("127.0.0.1", doc="Address the daemon binds to receive the UDP state stream.")
    state_port: int = field(11000, doc="UDP port of the state stream (MotoPlus app sends here).", min=0, max=65535)
    timeout_s: float = field(5.0, doc="Timeout of one controller request (s).", min=0.01)


@dataclass
class CellConfig:
    cell: str = field("twin", doc="Cell name: the <cell> in every Zenoh key arcloop/<cell>/...")
    zenoh: ZenohConfig = field(default_factory=ZenohConfig, doc="Zenoh session.")
    controller: ControllerConfig = field(default_factory=ControllerConfig, doc="The DX200 controller.")
    urdf: str = field("urdf/cell.urdf", doc="The cell URDF (relative to the repository or absolute).")

    def validate(self) -> None:
        if not _CELL_NAME.match(self.cell):
            raise ConfigError(f"cell: expected letters, digits, '_' or '-', got {self.cell!r}")


def load_cell_config(path: str | Path, override: dict | None = None) -> CellConfig:
    """Loads and validates a cell config; raises ConfigError naming the file and key."""
    return schema.load(CellConfig, path, override)


def cell_config_json(path: str) -> str:
    """The resolved config as JSON with its digest: what the daemon reads (one schema)."""
    cfg = load_cell_config(path)
    data = schema.to_dict(cfg)
    data["_digest"] = schema.digest(cfg)
    data["_source"] = str(Path(path).resolve())
    return json.dumps(data)
