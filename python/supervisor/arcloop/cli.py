"""The ``arcloop`` command (also ``python -m arcloop``).

Subcommands live in their own modules and are imported only when run; each module
exposes ``add_arguments(parser)`` and ``run(args) -> int``. Every command and nested subcommand
(``arcloop twin dx200``, ``arcloop cell check``) takes ``--version``, ``-v``, ``--log-level`` and
``--config`` (the cell config), before or after its name; every help shows the defaults. Output
piped into a program that stops reading (``arcloop ... | head``) ends quietly.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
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


LOG_LEVELS = ["debug", "info", "warning", "error"]
#: the top level's values of the common options; a subcommand's own copies default to "not given"
#: (argparse.SUPPRESS) so that ``arcloop --log-level debug build ...`` is not undone by the subparser
COMMON_DEFAULTS = {"log_level": "info", "config": DEFAULT_CELL_CONFIG, "verbose": 0}


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every default once: not when the help text already names it, not for flags and empty values."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if "default" in text.lower() or d is None or d is False or d is argparse.SUPPRESS or d == [] or d == "" \
                or isinstance(action, (argparse._StoreTrueAction, argparse._CountAction, argparse._VersionAction)):
            return text
        return super()._get_help_string(action)


def _common(parser: argparse.ArgumentParser, top: bool) -> None:
    def default(key: str) -> object:
        return COMMON_DEFAULTS[key] if top else argparse.SUPPRESS
    parser.add_argument("--version", action="version", version=f"arcloop {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=default("verbose"),
                        help="more log output (-v: debug; same as --log-level debug)")
    parser.add_argument("--log-level", default=default("log_level"), choices=LOG_LEVELS,
                        help="logging level of the arcloop logger (default: info)")
    parser.add_argument("--config", default=default("config"), metavar="CELL.yaml",
                        help=f"the cell config (default: {DEFAULT_CELL_CONFIG})")


def _nested(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The subparsers of ``parser`` (one level)."""
    out: list[argparse.ArgumentParser] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            out.extend(dict.fromkeys(action.choices.values()))
    return out


def _finish(parser: argparse.ArgumentParser, top: bool) -> None:
    """Common options and the defaults formatter on every nested subcommand a command module made."""
    for sp in _nested(parser):
        sp.formatter_class = HelpFormatter
        if not any("--log-level" in a.option_strings for a in sp._actions):
            _common(sp, top=False)
        _finish(sp, top=False)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="arcloop", description="arcloop: closed-loop WAAM cell controller",
                                     formatter_class=HelpFormatter)
    _common(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=HelpFormatter)
        _common(p, top=False)
        mod = importlib.import_module(module)
        mod.add_arguments(p)
        p.set_defaults(_module=mod)
        _finish(p, top=False)
    return parser


def configure_logging(level: str) -> None:
    logger = logging.getLogger("arcloop")
    logger.setLevel(getattr(logging, level.upper()))
    if not logger.handlers:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
        logger.addHandler(h)
    logger.propagate = False


def _quiet_stdout() -> None:
    """The reader of stdout went away (``| head``): point stdout at /dev/null so the interpreter's final
    flush does not raise again, and stop without a traceback."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except BrokenPipeError:
        _quiet_stdout()
        return 141   # 128 + SIGPIPE, what a shell reports for a command killed by the broken pipe


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    if args.verbose and args.log_level == COMMON_DEFAULTS["log_level"]:
        args.log_level = "debug"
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
