"""Flame tracking per frame: arcloop's C++ FlameTracker (full frame and ROI mode; pure C++ and
through arcloop.core) next to the lab's method in NumPy + OpenCV-Python, on the same frames in
the same run. Frames: a moving arc with noise, a warm part and spatter, 16-bit raw counts, at
320x240 (the A320) and 640x512; plus the 50 real 8-bit FLIR frames (full frame).

    python bench/flame_tracker_bench.py [--build build] [--frames 60] [--repeats 20]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python" / "supervisor"))


def lab_method(cv2, frame: np.ndarray, floor: float):
    """docs/process.md, camera, as the lab ran it."""
    thr = max(floor, 0.8 * float(frame.max()))
    mask = (frame > thr).astype(np.uint8)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=4)
    best, best_mean = None, -1.0
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] > 4:
            mean = float(frame[labels == i].mean())
            if mean > best_mean:
                best, best_mean = i, mean
    return None if best is None else centroids[best]


def make_sequence(w: int, h: int, n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    frames = []
    for k in range(n):
        u = w * (0.3 + 0.4 * k / max(1, n - 1))  # the arc travels across the middle of the image
        v = h * 0.45 + 3.0 * np.sin(k / 5.0)
        img = 6000 + 2500 / (1 + np.exp(-(yy - v - 40) / 6)) + rng.normal(0, 150, (h, w))
        img += 40000 * np.exp(-0.5 * (((xx - u) / 6) ** 2 + ((yy - v) / 9) ** 2))
        for _ in range(3):  # spatter: small hot droplets anywhere
            x, y = rng.integers(5, w - 5), rng.integers(5, h - 5)
            img[y:y + 2, x:x + 2] = 38000
        frames.append(np.clip(np.rint(img), 0, 65535).astype(np.uint16))
    return frames


def time_per_frame(fn, frames, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        for f in frames:
            t0 = time.perf_counter()
            fn(f)
            ts.append(time.perf_counter() - t0)
    return statistics.median(ts) * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default=str(REPO / "build"), help="CMake build directory")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    import cv2

    from arcloop import core

    exe = Path(args.build) / "flame_tracker_bench"
    if not exe.exists():
        print(f"{exe} not built (cmake --build {args.build} --target flame_tracker_bench)", file=sys.stderr)
        return 1
    print(f"OpenCV-Python {cv2.__version__} ({cv2.getNumThreads()} threads), NumPy {np.__version__}; "
          f"{args.frames} frames x {args.repeats} repeats, median per frame")
    print(f"{'frames':<22}{'lab NumPy+cv2':>14}{'C++ full':>11}{'C++ ROI':>10}{'core full':>11}{'core ROI':>10}"
          f"{'full x':>9}{'ROI x':>9}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sets = [(f"synthetic {w}x{h} 16-bit", f"s{w}x{h}", make_sequence(w, h, args.frames, w), 10000.0)
                for (w, h) in ((320, 240), (640, 512))]
        real_dir = REPO / "fixtures" / "ir_frames" / "aluminium"
        real = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted(real_dir.glob("frame_*.png"))]
        sets.append(("real 240x320 8-bit", "real", real, 128.0))
        for label, prefix, frames, floor in sets:
            for i, f in enumerate(frames):
                cv2.imwrite(f"{tmp}/{prefix}_{i:03d}.png", f)
            out = subprocess.run([str(exe), tmp, prefix, str(len(frames)), str(args.repeats)], check=True,
                                 capture_output=True, text=True).stdout
            cpp = json.loads(out)
            lab_us = time_per_frame(lambda f: lab_method(cv2, f, floor), frames, args.repeats)
            full = core.FlameTracker(roi_tracking=False)
            core_full = time_per_frame(full.detect, frames, args.repeats)
            roi = core.FlameTracker()
            core_roi = time_per_frame(roi.detect, frames, args.repeats)
            # Same answers as the lab's method (full frame).
            agree = sum(
                (lambda a, b: (a is None and b is None) or (a is not None and b is not None and
                                                            abs(a.u - b[0]) < 1e-6 and abs(a.v - b[1]) < 1e-6))(
                    full.detect(f), lab_method(cv2, f, floor)) for f in frames)
            # Real frames are unrelated snapshots (the arc jumps): ROI mode is not meaningful there.
            roi_cell = f"{cpp['roi_us']:>10.1f}" if prefix != "real" else f"{'-':>10}"
            core_roi_cell = f"{core_roi:>10.1f}" if prefix != "real" else f"{'-':>10}"
            roi_ratio = f"{lab_us / cpp['roi_us']:>8.0f}x" if prefix != "real" else f"{'-':>9}"
            print(f"{label:<22}{lab_us:>12.1f}us{cpp['full_us']:>11.1f}{roi_cell}{core_full:>11.1f}{core_roi_cell}"
                  f"{lab_us / cpp['full_us']:>8.1f}x{roi_ratio}   agree {agree}/{len(frames)}, "
                  f"ROI hits {cpp['from_roi']}/{cpp['detected_roi']}")
            rows.append({"frames": label, "lab_us": lab_us, **cpp, "core_full_us": core_full,
                         "core_roi_us": core_roi, "agree": agree})
    print("(times in us per frame; 'full x' / 'ROI x' = lab time / C++ time; core = through arcloop.core "
          "incl. the Python call)")
    print("json " + json.dumps(rows, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
