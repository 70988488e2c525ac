"""The ``arcloop`` command (also ``python -m arcloop``).

Subcommands live in their own modules and are imported only when run; each module
exposes ``add_arguments(parser)`` and ``run(args) -> int``. Every subcommand takes
``--version``, ``--log-level`` and ``--config`` (the cell config).
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from arcloop import __version__

# (name, module, one-line help). Modules import their heavy dependencies inside run().
COMMANDS: list[tuple[str, str, str]] = [
    ("status", "arcloop.commands.status", "query a running daemon's status"),
    ("config", "arcloop.commands.config_cmd", "check a config file or print the config schema"),
    ("build", "arcloop.commands.build", "build a part layer by layer (closed or open loop) against the twin or a cell"),
    ("report", "arcloop.commands.report", "write report.json and plots for a build folder"),
    ("export", "arcloop.commands.export", "a build's per-segment table as Parquet or CSV"),
    ("replay", "arcloop.commands.replay", "serve a recorded build (DIR/build.mcap) on the live port"),
    ("demo", "arcloop.commands.demo", "what `make demo` runs"),
    ("jbi", "arcloop.commands.jbi", "check INFORM .JBI jobs, or write a planned layer as a job"),
    ("twin", "arcloop.commands.twin", "the digital twin: dx200 (controller emulator), calibrate (plant fit)"),
    ("fit", "arcloop.commands.fit", "fit the speed -> bead height model to calibration pairs"),
    ("plan", "arcloop.commands.plan", "plan every layer of a part: heights, speeds, torch poses, joints"),
    ("experiment", "arcloop.commands.experiment", "run an experiment against the twin (paper-cases)"),
    ("cell", "arcloop.commands.cell", "commission a cell without welding (cell check)"),
]

DEFAULT_CELL_CONFIG = "config/cell.yaml"


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--version", action="version", version=f"arcloop {__version__}")
    parser.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"],
                        help="logging level of the arcloop logger (default: info)")
    parser.add_argument("--config", default=DEFAULT_CELL_CONFIG, metavar="CELL.yaml",
                        help=f"the cell config (default: {DEFAULT_CELL_CONFIG})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="arcloop", description="arcloop: closed-loop WAAM cell controller")
    _common(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        _common(p)
        mod = importlib.import_module(module)
        mod.add_arguments(p)
        p.set_defaults(_module=mod)
    return parser


def configure_logging(level: str) -> None:
    logger = logging.getLogger("arcloop")
    logger.setLevel(getattr(logging, level.upper()))
    if not logger.handlers:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
        logger.addHandler(h)
    logger.propagate = False


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    configure_logging(args.log_level)
    from arcloop.config.schema import ConfigError

    try:
        return int(args._module.run(args) or 0)
    except ConfigError as e:
        print(f"arcloop {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"arcloop {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
