"""``arcloop fit CSV``: fit the speed -> bead height model to calibration pairs (robust by default)."""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

SPEED_NAMES = ("torch_speed_mm_s", "speed_mm_s", "v_mm_s", "v", "speed", "vel", "velocity")
HEIGHT_NAMES = ("bead_height_mm", "height_mm", "dh_mm", "dh", "height")
#: below this R^2 (log space) the fit is flagged: the pairs do not follow one power law
LOW_R2 = 0.8


@dataclass
class Pairs:
    """The calibration pairs of a CSV: values, their CSV line numbers, the columns used, the rows skipped."""

    v: list[float] = field(default_factory=list)
    h: list[float] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)
    speed_column: str = ""
    height_column: str = ""
    skipped_lines: list[int] = field(default_factory=list)   #: non-positive (or non-finite) speed or height


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("csv", metavar="CSV", help="calibration pairs: a header row, then torch speed (mm/s) and bead "
                                              "height (mm) columns")
    p.add_argument("--speed-column", default=None, help=f"speed column name (default: first of {', '.join(SPEED_NAMES)}"
                                                        f" present, else column 1)")
    p.add_argument("--height-column", default=None, help="height column name (default: first of "
                                                         f"{', '.join(HEIGHT_NAMES)} present, else column 2)")
    p.add_argument("--ols", action="store_true", help="plain least squares on every row (no outlier rejection)")
    p.add_argument("--threshold", type=float, default=3.5, help="outlier threshold in robust sigmas (default 3.5)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.add_argument("--out", metavar="PROC.yaml", help="write a process model YAML (config/process schema)")
    p.add_argument("--name", help="process name for --out (default: the CSV's stem)")
    p.add_argument("--feed-ipm", type=float, default=160.0, help="wire feed rate of the calibration (default 160)")
    p.add_argument("--wire", default="ER4043", help="wire alloy (default ER4043)")
    p.add_argument("--v-min", type=float, help="speed bounds for --out (default: the speeds used by the fit)")
    p.add_argument("--v-max", type=float, help="upper speed bound for --out (default: the fastest speed used)")
    p.add_argument("--plot", metavar="PNG", help="plot the pairs, the fit and the rejected rows (log-log) to PNG")


def read_pairs(path: Path, speed_col: str | None, height_col: str | None) -> Pairs:
    from arcloop.config.schema import ConfigError

    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    if not rows:
        raise ConfigError(f"{path}: empty file, expected a header and speed,height rows")
    header = [c.strip() for c in rows[0]]

    def pick(wanted: str | None, names: tuple[str, ...], default: int, what: str) -> int:
        if wanted is not None:
            if wanted not in header:
                raise ConfigError(f"{path}: line 1: no column {wanted!r} for the {what} (columns: {', '.join(header)})")
            return header.index(wanted)
        for n in names:
            if n in header:
                return header.index(n)
        if len(header) <= default:
            raise ConfigError(f"{path}: line 1: expected at least {default + 1} columns, got {len(header)}")
        return default

    i_v = pick(speed_col, SPEED_NAMES, 0, "speed")
    i_h = pick(height_col, HEIGHT_NAMES, 1, "height")
    pairs = Pairs(speed_column=header[i_v], height_column=header[i_h])
    for lineno, row in enumerate(rows[1:], start=2):
        try:
            a, b = float(row[i_v]), float(row[i_h])
        except (ValueError, IndexError):
            raise ConfigError(f"{path}: line {lineno}: expected numbers in columns {header[i_v]!r} and "
                              f"{header[i_h]!r}, got {row!r}") from None
        if not (math.isfinite(a) and math.isfinite(b)) or a <= 0 or b <= 0:
            pairs.skipped_lines.append(lineno)   # ln v, ln dh undefined: skipped, counted, reported
            continue
        pairs.v.append(a)
        pairs.h.append(b)
        pairs.lines.append(lineno)
    if len(pairs.v) < 3:
        raise ConfigError(f"{path}: needs at least 3 rows with positive speed and height, got {len(pairs.v)}"
                          f"{f' ({len(pairs.skipped_lines)} non-positive skipped)' if pairs.skipped_lines else ''}")
    return pairs


def _brief(items: list[str], n: int = 5) -> str:
    return ", ".join(items[:n]) + (f" and {len(items) - n} more" if len(items) > n else "")


def plot_fit(path: Path, pairs: Pairs, fit: object, title: str) -> None:
    """Log-log scatter of the pairs, the fitted line, the rejected rows circled (atomic PNG)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from arcloop.util.atomic import write_bytes

    v, h = np.array(pairs.v), np.array(pairs.h)
    out = np.zeros(v.size, bool)
    out[list(fit.outliers)] = True
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.loglog(v[~out], h[~out], "o", label=f"used ({int((~out).sum())})")
    if out.any():
        ax.loglog(v[out], h[out], "x", color="r", ms=9, label=f"rejected ({int(out.sum())})")
    vv = np.geomspace(v.min(), v.max(), 50)
    ax.loglog(vv, np.exp(fit.a * np.log(vv) + fit.b), "k-",
              label=f"dh = exp({fit.b:.3f}) v^{fit.a:.3f}, R^2 {fit.r2:.3f}")
    ax.set_xlabel(f"{pairs.speed_column} (torch speed, mm/s)")
    ax.set_ylabel(f"{pairs.height_column} (bead height, mm)")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from arcloop import core
    from arcloop.config.process import ProcessConfig, save_process
    from arcloop.config.schema import ConfigError

    path = Path(args.csv)
    pairs = read_pairs(path, args.speed_column, args.height_column)
    v, h = pairs.v, pairs.h
    try:
        if args.ols:
            fit = core.SpeedHeightModel.fit_ols(np.array(v), np.array(h))
        else:
            fit = core.SpeedHeightModel.fit(np.array(v), np.array(h), outlier_threshold=args.threshold)
    except ValueError as e:
        raise ConfigError(f"{path}: {e}") from None
    result = fit.to_dict()
    result.pop("used", None)
    result.update({"file": str(path), "rows": len(v), "robust": not args.ols,
                   "columns": {"speed": pairs.speed_column, "height": pairs.height_column},
                   "skipped_non_positive": len(pairs.skipped_lines), "skipped_lines": pairs.skipped_lines,
                   "low_r2": fit.r2 < LOW_R2,
                   "outlier_rows": [{"row": i, "line": pairs.lines[i], "v_mm_s": v[i], "dh_mm": h[i]}
                                    for i in fit.outliers]})
    used_v = [v[i] for i in fit.used]
    if args.out:
        v_min = args.v_min if args.v_min is not None else min(used_v)
        v_max = args.v_max if args.v_max is not None else max(used_v)
        cfg = ProcessConfig(name=args.name or path.stem, a=fit.a, b=fit.b, v_min_mm_s=v_min, v_max_mm_s=v_max,
                            wire=args.wire, feed_ipm=args.feed_ipm,
                            source=f"arcloop fit {'--ols ' if args.ols else ''}{path.name}",
                            a_stderr=fit.a_stderr, b_stderr=fit.b_stderr, r2=fit.r2, n_used=fit.n_used,
                            outliers=list(fit.outliers))
        cfg.validate()
        save_process(cfg, args.out)
        result["out"] = str(args.out)
    if args.plot:
        plot_fit(Path(args.plot), pairs, fit, f"{path.name}: {'least squares' if args.ols else 'robust fit'}")
        result["plot"] = str(args.plot)
    if fit.r2 < LOW_R2:
        print(f"arcloop fit: warning: {path}: R^2 = {fit.r2:.3f} (log space) is below {LOW_R2}: the pairs do not "
              f"follow one power law well; check the columns and the data before using this model", file=sys.stderr)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{path}: {len(v)} rows, {'least squares' if args.ols else 'robust fit'}")
    print(f"  columns: speed {pairs.speed_column!r}, height {pairs.height_column!r}")
    if pairs.skipped_lines:
        print(f"  skipped {len(pairs.skipped_lines)} rows with a non-positive speed or height (lines "
              f"{_brief([str(n) for n in pairs.skipped_lines])})")
    print(f"  ln dh = a ln v + b   a = {fit.a:.4f} +- {fit.a_stderr:.4f}   b = {fit.b:.4f} +- {fit.b_stderr:.4f}")
    print(f"  R^2 = {fit.r2:.4f} on {fit.n_used} rows (log space), residual sd {fit.residual_std:.4f}")
    if fit.outliers:
        print(f"  rejected rows: {len(fit.outliers)}: " + _brief(
            [f"line {pairs.lines[i]} ({v[i]:g} mm/s -> {h[i]:g} mm)" for i in fit.outliers]))
    model = fit.model
    print(f"  e.g. v = 5 mm/s -> {model.height(5.0):.3f} mm, v = 15 mm/s -> {model.height(15.0):.3f} mm")
    if args.out:
        print(f"  wrote {args.out}")
    if args.plot:
        print(f"  plot {args.plot}")
    return 0
