"""Build reports: ``DIR/report.json`` and the plots a WAAM engineer looks at.

Everything is read back from the build store, so ``arcloop report DIR`` works on any
build, finished, stopped or crashed. Files are written atomically.
"""
from __future__ import annotations

import io
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from arcloop.util.atomic import write_bytes as atomic_write_bytes
from arcloop.loop.store import BuildStore

log = logging.getLogger("arcloop.report")


def true_heights(store: BuildStore) -> dict[int, np.ndarray]:
    """The twin's true per-segment surface after each welded layer (layer -> heights, mm, the plan's
    flattened frame): the last row of the plant's ``history`` in the state saved after that layer.
    Empty on a real cell (no twin state) and for dry-run layers (nothing welded, no state saved). A state
    that cannot be read is skipped with a warning: the measured figures stand without it."""
    out: dict[int, np.ndarray] = {}
    for layer, blob in store.twin_states():
        try:
            with np.load(io.BytesIO(blob), allow_pickle=False) as z:
                hist = np.asarray(z["history"], float)
        except Exception as e:
            log.warning("layer %d: the twin state saved after it cannot be read (%s): no true heights", layer, e)
            continue
        if hist.ndim == 2 and hist.shape[0]:
            out[layer] = hist[-1]
    return out


def layer_errors(store: BuildStore) -> dict[str, Any]:
    """Per completed layer: planned heights, measured heights, errors, commanded speeds and, on the
    twin, the true heights (``h_true``, NaN where no twin state exists) and true errors (``e_true``)."""
    out: dict[str, Any] = {"index": [], "h_d": [], "h": [], "e": [], "v": [], "dh_target": [],
                           "h_true": [], "e_true": []}
    truth = true_heights(store)
    for rec in store.layers():
        if rec.state != "complete":
            continue
        plan = store.plan_layer(rec.layer)
        hs = store.heights(rec.layer)
        out["index"].append(rec.layer)
        out["h_d"].append(plan["h_d"])
        out["h"].append(hs["height_mm"])
        out["e"].append(hs["error_mm"])
        out["v"].append(rec.v_cmd if rec.v_cmd is not None else np.full(plan["h_d"].shape, np.nan))
        out["dh_target"].append(rec.dh_target if rec.dh_target is not None else np.full(plan["h_d"].shape, np.nan))
        t = truth.get(rec.layer)
        if t is None or t.shape != plan["h_d"].shape:
            t = np.full(plan["h_d"].shape, np.nan)
        out["h_true"].append(t)
        out["e_true"].append(t - np.asarray(plan["h_d"], float))
    return out


def _finite_or_none(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def summarize(store: BuildStore, data: dict[str, Any] | None = None) -> dict[str, Any]:
    data = data if data is not None else layer_errors(store)
    layers = []
    for i, e, v, et in zip(data["index"], data["e"], data["v"], data["e_true"]):
        good = e[np.isfinite(e)]
        # the truth over every segment: the plant's surface exists where the camera saw nothing
        true = et if np.isfinite(et).all() else None
        layers.append({
            "index": int(i),
            "rmse_mm": _finite_or_none(float(np.sqrt(np.mean(good ** 2)))) if good.size else None,
            "max_abs_error_mm": _finite_or_none(float(np.max(np.abs(good)))) if good.size else None,
            "measured_segments": int(good.size),
            "true_rmse_mm": _finite_or_none(float(np.sqrt(np.mean(true ** 2)))) if true is not None else None,
            "true_max_abs_error_mm": _finite_or_none(float(np.max(np.abs(true)))) if true is not None else None,
            "v_min_mm_s": _finite_or_none(float(np.nanmin(v))) if np.isfinite(v).any() else None,
            "v_max_mm_s": _finite_or_none(float(np.nanmax(v))) if np.isfinite(v).any() else None,
        })
    rmses = [entry["rmse_mm"] for entry in layers if entry["rmse_mm"] is not None]
    true_rmses = [entry["true_rmse_mm"] for entry in layers if entry["true_rmse_mm"] is not None]

    meta = store.meta
    return {
        "planned_layers": store.planned_layers(),
        "completed_layers": len(layers),
        "mode": meta("mode", None),
        "model": meta("model_name", None),
        "layers": layers,
        "max_rmse_mm": max(rmses) if rmses else None,
        "final_rmse_mm": rmses[-1] if rmses else None,
        # the twin's ground truth (the plant's surface against the plan; None on a real cell): what the
        # part is, where the two figures above are what the camera chain measured of it
        "true_max_rmse_mm": max(true_rmses) if true_rmses else None,
        "true_final_rmse_mm": true_rmses[-1] if true_rmses else None,
        "wall_s": meta("wall_s", 0.0),
        "frames_processed": meta("frames_processed", 0),
        "jobs_sent": sum(1 for ev in store.events("job_sent")),
        "speedup_over_real_time": meta("speedup_over_real_time", None),
        # the twin's controller time (s): all of it, and the arc-on + motion part the speed-up counts
        "controller_time_s": meta("sim_s", None),
        "motion_arc_time_s": meta("motion_arc_s", None),
        "pauses": [ev["message"] for ev in store.events("pause")],
        "dry_run": bool((meta("options", {}) or {}).get("dry_run", False)),
        "aborted_jobs": [{"layer": ev["layer"], "reason": ev["message"]} for ev in store.events("layer_aborted")],
        "controller_stops": [{"layer": ev["layer"], "confirmed": bool((ev["data"] or {}).get("confirmed")),
                              "reason": (ev["data"] or {}).get("reason")} for ev in store.events("controller_stop")],
        "standoff_events": [{"layer": ev["layer"], "source": (ev["data"] or {}).get("source"), "message": ev["message"]}
                            for ev in store.events("standoff")],
    }


#: the RMS height error per layer an engineer accepts, drawn on the RMS plot (mm): about a third of one
#: layer's increment on the demonstration tube (1.49..1.86 mm); ``arcloop report --tolerance-mm`` changes it
DEFAULT_TOLERANCE_MM = 0.5


def _plots(store: BuildStore, data: dict[str, Any], summary: dict[str, Any], out: Path,
           tolerance_mm: float = DEFAULT_TOLERANCE_MM) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    if not data["index"]:
        return written
    idx = np.array(data["index"])
    title = f"{summary.get('mode') or ''} loop, {summary.get('model') or ''} model".strip()

    def save(fig, name: str) -> None:
        import io

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        atomic_write_bytes(out / name, buf.getvalue())
        written.append(name)

    # 1. RMS error per layer, from 0, against the tolerance: the one number per layer an engineer judges
    fig, ax = plt.subplots(figsize=(7, 4))
    rmse = np.array([entry["rmse_mm"] if entry["rmse_mm"] is not None else np.nan for entry in summary["layers"]])
    ax.plot(idx, rmse, "o-", ms=3, label="RMS height error of the layer, measured")
    true_rmse = np.array([entry["true_rmse_mm"] if entry.get("true_rmse_mm") is not None else np.nan
                          for entry in summary["layers"]])
    if np.isfinite(true_rmse).any():
        ax.plot(idx, true_rmse, "s-", ms=3, color="C2", lw=1, label="RMS height error, true (twin plant)")
    ax.axhline(tolerance_mm, color="r", ls="--", lw=1, label=f"tolerance {tolerance_mm:g} mm")
    over = np.isfinite(rmse) & (rmse > tolerance_mm)
    if over.any():
        ax.plot(idx[over], rmse[over], "o", color="r", ms=4, label=f"measured over the tolerance ({int(over.sum())} layers)")
    both = np.concatenate([rmse, true_rmse])
    top = float(np.nanmax(both)) if np.isfinite(both).any() else tolerance_mm
    ax.set_ylim(0, 1.1 * max(top, tolerance_mm))
    ax.set_xlabel("layer")
    ax.set_ylabel("RMS height error (mm)")
    ax.set_title(f"RMS height error per layer ({title})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right", framealpha=0.85)   # y starts at 0: the bottom is usually free
    save(fig, "rmse_per_layer.png")

    # 2. error map layer x segment, the seam (path point 0, where every layer's arc starts or stops) in
    # the middle: the arc-start deficit and the arc-stop excess sit side by side instead of at the edges
    e = np.vstack(data["e"])
    n_seg = e.shape[1]
    shift = n_seg // 2
    order = np.roll(np.arange(n_seg), shift)            # column j shows segment order[j]
    fig, ax = plt.subplots(figsize=(7, 5))
    lim = max(0.5, float(np.nanmax(np.abs(e)))) if np.isfinite(e).any() else 1.0
    im = ax.imshow(e[:, order], aspect="auto", origin="lower", cmap="coolwarm", vmin=-lim, vmax=lim,
                   extent=(-0.5, n_seg - 0.5, idx[0] - 0.5, idx[-1] + 0.5), interpolation="nearest")
    fig.colorbar(im, ax=ax, label="measured - desired height (mm); blank = missing")
    seam_x = shift - 0.5
    ax.axvline(seam_x, color="k", lw=1.5, ls="--", label="seam: arc start / stop (path point 0)")
    ticks = np.arange(0, n_seg, max(1, n_seg // 10))
    ax.set_xticks(ticks, [str(order[t]) for t in ticks])
    ax.set_xlabel("segment (path order, the seam centred)")
    ax.set_ylabel("layer")
    ax.set_title("Height error map")
    ax.legend(fontsize=8, loc="upper right", framealpha=0.8)
    save(fig, "error_map.png")

    # 3. speed profiles of chosen layers: commanded speed against the target increment and the increment
    # the camera measured (this layer's measured height - the previous layer's)
    chosen = sorted({int(idx[0]), int(idx[len(idx) // 2]), int(idx[-1])})
    fig, axes = plt.subplots(len(chosen), 1, figsize=(7, 2.8 * len(chosen)), sharex=True, squeeze=False)
    by_layer = {int(i): j for j, i in enumerate(idx)}
    for ax, li in zip(axes[:, 0], chosen):
        j = by_layer[li]
        seg = np.arange(len(data["v"][j]))
        prev = data["h"][by_layer[li - 1]] if (li - 1) in by_layer else (0.0 if li == idx[0] == 0 else None)
        h1 = ax.step(seg, data["v"][j], where="mid", color="C0", label="commanded speed (mm/s)")
        ax.set_ylabel("speed (mm/s)", color="C0")
        ax2 = ax.twinx()
        h2 = ax2.plot(seg, data["dh_target"][j], "r.", label="target increment (mm)")
        handles = h1 + h2
        if prev is not None:
            h3 = ax2.plot(seg, data["h"][j] - prev, "gx", ms=4, label="measured increment (mm)")
            handles += h3
        ax2.set_ylabel("increment (mm)", color="r")
        ax.set_title(f"layer {li}")
        ax.grid(alpha=0.3)
        ax.legend(handles=handles, labels=[h.get_label() for h in handles], fontsize=7, loc="upper right",
                  framealpha=0.8)
    axes[-1, 0].set_xlabel("segment (path order)")
    save(fig, "speed_profiles.png")

    # 4. the part as built against as planned: side view of the two extreme segments, each height swept
    # about the rotation axis at its radius (angled layers); equal axes, so the bend is not distorted
    r = store.meta("segment_radius_mm", None)
    radius = None if r is None else np.asarray(r, float)
    h_d = np.vstack(data["h_d"])
    h = np.vstack(data["h"])
    h_true = np.vstack(data["h_true"])
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    if radius is not None and radius.size == h_d.shape[1]:
        for k, name, colour in ((int(np.argmin(radius)), "inner", "C0"), (int(np.argmax(radius)), "outer", "C1")):
            rk = radius[k]
            curves = [(h[:, k], "o", "as measured"), (h_d[:, k], "--", "planned")]
            if np.isfinite(h_true[:, k]).any():
                curves.insert(1, (h_true[:, k], "-", "true (twin plant)"))
            for hh, style, lab in curves:
                phi = hh / rk
                ax.plot(rk * np.cos(phi), rk * np.sin(phi), style, color=colour, ms=3, lw=1,
                        label=f"{name} wall (segment {k}), {lab}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("distance from the rotation axis (mm)")
        ax.set_ylabel("height swept about the axis (mm)")
    else:
        for k in (0, h_d.shape[1] // 2):
            ax.plot(idx, h_d[:, k], "-", label=f"segment {k} planned")
            ax.plot(idx, h[:, k], "o", ms=2, label=f"segment {k} as measured")
            if np.isfinite(h_true[:, k]).any():
                ax.plot(idx, h_true[:, k], "-", lw=1, label=f"segment {k} true (twin plant)")
        ax.set_xlabel("layer")
        ax.set_ylabel("height (mm)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    ax.set_title("Part shape: as built vs planned")
    ax.grid(alpha=0.3)
    save(fig, "shape.png")
    return written


def write_report(build_dir: str | Path, plots: bool = True,
                 tolerance_mm: float = DEFAULT_TOLERANCE_MM, out_dir: str | Path | None = None) -> dict[str, Any]:
    """report.json (+ plots) of the build in ``build_dir``, written to ``out_dir`` (default: the build
    folder). The store is opened read-only: a report never changes a build, and works on read-only media."""
    build_dir = Path(build_dir)
    out = Path(out_dir) if out_dir is not None else build_dir
    with BuildStore.open(build_dir / "build.sqlite", readonly=True) as store:
        data = layer_errors(store)
        summary = summarize(store, data)
        summary["tolerance_mm"] = tolerance_mm
        summary["layers_over_tolerance"] = [entry["index"] for entry in summary["layers"]
                                            if entry["rmse_mm"] is not None and entry["rmse_mm"] > tolerance_mm]
        if plots:
            summary["plots"] = _plots(store, data, summary, out, tolerance_mm)
    atomic_write_bytes(out / "report.json", json.dumps(summary, indent=2).encode())
    return summary
