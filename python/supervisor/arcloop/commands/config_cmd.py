"""``arcloop config check FILE`` validates a cell config; ``arcloop config schema`` lists its keys."""
from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=["check", "schema"])
    p.add_argument("file", nargs="?", help="config file to check (default: --config)")


def run(args: argparse.Namespace) -> int:
    from arcloop.config import schema
    from arcloop.config.cell import CellConfig, load_cell_config

    if args.action == "schema":
        for key, tp, default, doc in schema.describe(CellConfig):
            print(f"{key:32s} {tp:18s} {default:20s} {doc}")
        return 0
    path = args.file or args.config
    cfg = load_cell_config(path)
    print(json.dumps({"file": path, "valid": True, "cell": cfg.cell, "digest": schema.digest(cfg)}))
    return 0
