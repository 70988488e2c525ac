"""What the operator reads on the console: the layer progress and the summaries of a command.

On a terminal, ``rich`` draws a live progress bar (layer, RMS error, missing segments, ETA) and
tables; anywhere else (a pipe, a log file, CI) the same information comes as one plain line per
layer and ``key: value`` lines, with no escape codes. Progress goes to stderr, results to stdout.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO


def is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):   # a closed or fake stream
        return False


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.4g}"
    return "n/a" if v is None else str(v)


class LayerProgress:
    """Called after each layer with (outcome, end layer): a rich bar on a terminal, plain lines otherwise.
    ``eta_s`` is the estimate after the last call (the build publishes it on build/status)."""

    def __init__(self, total: int, stream: TextIO | None = None, force_plain: bool = False) -> None:
        self.total = total
        self.stream = stream or sys.stderr
        self.t0 = time.monotonic()
        self.done = 0
        self.eta_s = 0.0
        self._rich: Any = None
        self._task: Any = None
        if not force_plain and is_terminal(self.stream):
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._rich = Progress(TextColumn("layer"), MofNCompleteColumn(), BarColumn(),
                                  TextColumn("{task.fields[info]}"), TimeRemainingColumn(),
                                  console=Console(file=self.stream), transient=False)
            self._task = self._rich.add_task("build", total=total, info="")
            self._rich.start()

    def __call__(self, outcome: Any, end: int) -> None:
        self.done += 1
        elapsed = time.monotonic() - self.t0
        self.eta_s = elapsed / self.done * max(0, end - outcome.layer - 1)
        rmse = "n/a" if outcome.rmse_mm is None else f"{outcome.rmse_mm:.2f} mm"
        info = f"rmse {rmse}  missing {outcome.missing}"
        if self._rich is not None:
            self._rich.update(self._task, completed=outcome.layer + 1, info=info)
            if outcome.layer + 1 >= end:
                self.close()
            return
        eta = self.eta_s
        self.stream.write(f"layer {outcome.layer + 1}/{self.total}  {info}  "
                          f"eta {int(eta // 60)}:{int(eta % 60):02d}\n")
        self.stream.flush()

    def close(self) -> None:
        if self._rich is not None:
            self._rich.stop()
            self._rich = None


def print_summary(title: str, values: dict[str, Any], stream: TextIO | None = None) -> None:
    """A titled key/value summary: a rich table on a terminal, ``key: value`` lines otherwise."""
    stream = stream or sys.stdout
    if is_terminal(stream):
        from rich.console import Console
        from rich.table import Table

        table = Table(title=title, show_header=False, title_justify="left")
        table.add_column("key", style="bold")
        table.add_column("value")
        for k, v in values.items():
            table.add_row(k, _fmt(v))
        Console(file=stream).print(table)
        return
    stream.write(f"{title}\n")
    for k, v in values.items():
        stream.write(f"  {k}: {_fmt(v)}\n")
    stream.flush()
