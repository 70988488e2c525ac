"""``arcloop export DIR --format parquet|csv --out FILE``: a build's per-segment table, one row per layer
and segment (arcloop.loop.export has the columns). Reads the build store read-only."""
from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="the build folder (holds build.sqlite)")
    p.add_argument("--format", default="parquet", choices=["parquet", "csv"], help="file format")
    p.add_argument("--out", required=True, metavar="FILE", help="the file to write (replaced atomically)")


def run(args: argparse.Namespace) -> int:
    from arcloop.loop.export import ExportError, export

    try:
        res = export(args.dir, args.out, args.format)
    except ExportError as e:
        print(f"arcloop export: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({"out": str(res.path), "format": args.format, "rows": res.rows, "layers": res.layers,
                      "layers_with_true_height": res.with_true_height}))
    return 0
