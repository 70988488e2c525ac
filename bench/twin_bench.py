"""The twin's speed: IR frames rendered per second against the camera's 30 fps, and plant layers
per second against the real layer time. Medians of repeated runs, printed next to the baseline."""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python" / "supervisor"))

from arcloop.twin.plant import Plant, default_plant_params  # noqa: E402
from arcloop.twin.renderer import Renderer, RendererConfig, Scene  # noqa: E402


def median_time(fn, n: int, repeats: int = 5) -> float:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t) / n)
    return statistics.median(out)


def main() -> None:
    r = Renderer(RendererConfig(), seed=0)
    d = np.linspace(1, 40, 20)
    p = np.array([10.0, 5.0, 500.0])
    scene = Scene(0, True, p, p + np.c_[-d, 0.2 * d, 0 * d], d)
    t_frame = median_time(lambda: r.render(scene).message(), 100)
    fps = r.config.fps
    print(f"renderer: {t_frame * 1e3:.2f} ms per 320x240 frame (render + encode) = {1 / t_frame:.0f} frames/s; "
          f"baseline: the A320 at {fps:.0f} fps -> {1 / t_frame / fps:.1f}x real time")
    params = default_plant_params()
    plant = Plant(params, 50, np.pi)
    v = np.linspace(5, 9, 50)
    t_layer = median_time(lambda: plant.deposit_layer(v, 1), 50)
    real = 50 * np.pi / v.mean()
    print(f"plant: {t_layer * 1e3:.2f} ms per layer ({params.samples_per_segment} samples/segment, noise on); "
          f"baseline: the real layer takes {real:.0f} s -> {real / t_layer:.0f}x real time")


if __name__ == "__main__":
    main()
