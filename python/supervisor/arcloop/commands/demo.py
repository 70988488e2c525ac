"""``arcloop demo``: what ``make demo`` runs.

Today: the foundation only. It starts the real daemon on loopback, sees its liveliness
token, queries its status over Zenoh and stops it, and says so. The closed-loop build
against the twin replaces this once it exists.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/demo", help="output folder")


def run(args: argparse.Namespace) -> int:
    from ..bus import Keys, get_json, open_session
    from ..config import load_cell_config
    from ..daemon_process import DaemonProcess
    from ..netutil import free_tcp_port
    from .. import schema

    cfg = load_cell_config(args.config)
    port = free_tcp_port()
    data = schema.to_dict(cfg)
    data["zenoh"] = {"mode": "peer", "listen": [f"tcp/127.0.0.1:{port}"], "connect": [], "multicast_scouting": False}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import yaml

    cell_file = out / "cell.yaml"
    cell_file.write_text(yaml.safe_dump(data))
    client = schema.from_mapping(type(cfg), {**data, "zenoh": {"mode": "peer", "connect": [f"tcp/127.0.0.1:{port}"]}})
    print("arcloop demo: the closed-loop build does not exist yet; running the foundation check:")
    print(f"  starting arcloopd on tcp/127.0.0.1:{port} (cell '{cfg.cell}') ...")
    session = open_session(client)
    try:
        with DaemonProcess(cell_file, cfg.cell, session) as d:
            status = get_json(session, Keys(cfg.cell).daemon_status)[0]
            print(f"  liveliness token {Keys(cfg.cell).alive('daemon')} seen; status: {json.dumps(status)}")
        print(f"  arcloopd stopped with exit code {d.proc.returncode}")
    finally:
        session.close()
    return 0
