"""``arcloop config check FILE``: validates a cell config, a part or a process model (the kind is told
by ``--kind`` or recognised from the file's keys); ``arcloop config schema [--kind K]`` lists its keys."""
from __future__ import annotations

import argparse
import json

KINDS = ("auto", "cell", "part", "process")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=["check", "schema"])
    p.add_argument("file", nargs="?", help="config file to check (default: --config)")
    p.add_argument("--kind", default="auto", choices=KINDS,
                   help="what the file is; auto: a part has path and angle_deg, a process model a and b, "
                        "anything else is a cell config")


def detect_kind(path: str) -> str:
    """part, process or cell, from the top-level keys of the YAML (a file that does not read is left to the
    cell loader, whose error names the file)."""
    from arcloop.config import schema
    from arcloop.config.schema import ConfigError

    try:
        data = schema.read_yaml(path)
    except ConfigError:
        return "cell"
    if isinstance(data, dict):
        if "path" in data and "angle_deg" in data:
            return "part"
        if "a" in data and "b" in data:
            return "process"
    return "cell"


def run(args: argparse.Namespace) -> int:
    from arcloop.config import schema
    from arcloop.config.cell import CellConfig, load_cell_config
    from arcloop.config.part import PartConfig, load_part
    from arcloop.config.process import ProcessConfig, load_process

    classes = {"cell": CellConfig, "part": PartConfig, "process": ProcessConfig}
    if args.action == "schema":
        for key, tp, default, doc in schema.describe(classes["cell" if args.kind == "auto" else args.kind]):
            print(f"{key:32s} {tp:18s} {default:20s} {doc}")
        return 0
    path = args.file or args.config
    kind = detect_kind(path) if args.kind == "auto" else args.kind
    if kind == "cell":
        cfg = load_cell_config(path)
        print(json.dumps({"file": path, "kind": kind, "valid": True, "cell": cfg.cell, "digest": schema.digest(cfg)}))
    elif kind == "part":
        part = load_part(path)
        print(json.dumps({"file": path, "kind": kind, "valid": True, "name": part.name,
                          "angle_deg": part.angle_deg, "path": part.path.kind}))
    else:
        proc = load_process(path)
        print(json.dumps({"file": path, "kind": kind, "valid": True, "name": proc.name, "a": proc.a, "b": proc.b,
                          "v_min_mm_s": proc.v_min_mm_s, "v_max_mm_s": proc.v_max_mm_s}))
    return 0
