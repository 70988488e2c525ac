"""``arcloop status``: the running daemon's status JSON (and whether it is alive)."""
from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--timeout", type=float, default=3.0, help="query timeout (s)")


def run(args: argparse.Namespace) -> int:
    from arcloop.bus.keys import Keys
    from arcloop.bus.session import get_json, open_session
    from arcloop.config.cell import load_cell_config

    cfg = load_cell_config(args.config)
    keys = Keys(cfg.cell)
    session = open_session(cfg)
    try:
        replies = get_json(session, keys.daemon_status, timeout_s=args.timeout)
    finally:
        session.close()
    if not replies:
        print(json.dumps({"alive": False, "cell": cfg.cell}))
        return 1
    print(json.dumps({"alive": True, **replies[0]}))
    return 0
