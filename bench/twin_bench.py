"""The twin's speed: IR frames rendered per second by the C++ core's rasterizer next to the NumPy reference
and against the camera's 30 fps, and plant layers per second against the real layer time. Medians of
repeated runs, printed next to the baseline measured in the same run."""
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
    d = np.linspace(1, 40, 20)
    p = np.array([10.0, 5.0, 500.0])
    # the twin cell's scene (no bead trail: the arc, its halo, the part glow, spatter) and one with a trail
    scenes = {"twin scene": Scene(0, True, p, hotness=1.0),
              "with a 20-point trail": Scene(0, True, p, p + np.c_[-d, 0.2 * d, 0 * d], d)}
    fps = RendererConfig().fps
    for name, scene in scenes.items():
        times = {}
        for backend in ("python", "core"):
            r = Renderer(RendererConfig(), seed=0, backend=backend)
            times[backend] = median_time(lambda: r.render(scene).message(), 200)
        tp, tc = times["python"], times["core"]
        print(f"renderer, {name}: C++ core {tc * 1e3:.3f} ms per 320x240 frame (render + encode) = "
              f"{1 / tc:.0f} frames/s; baseline, the NumPy reference: {tp * 1e3:.3f} ms = {1 / tp:.0f} frames/s "
              f"-> {tp / tc:.1f}x faster; the A320 at {fps:.0f} fps: {1 / tc / fps:.0f}x real time")
    # the drawing alone (the blobs onto the background), what moved into C++
    r = Renderer(RendererConfig(), seed=0, backend="core")
    bg = r._backgrounds[0]
    blobs = [(160.2, 126.0, 600.0, 18.0, 10.0, 0.0, 1.0, 3.0), (160.2, 120.0, 22000.0, 2.2, 3.0, 2500.0, 5.0, 4.0),
             (180.0, 100.0, 15000.0, 0.5, 0.5, 0.0, 1.0, 3.0)]
    b64 = blobs
    tc = median_time(lambda: r.draw(bg, b64, "core"), 500)
    tp = median_time(lambda: r.draw(bg, b64, "python"), 200)
    print(f"drawing (3 blobs: part glow, arc core + halo, one spatter): C++ {tc * 1e6:.0f} us; baseline, NumPy "
          f"{tp * 1e6:.0f} us -> {tp / tc:.1f}x")
    # the twin cell's path: drawn straight into the frame message on a held background, only in the blobs'
    # box, against drawing the whole frame and encoding it (the path before)
    from arcloop.bus.frames import encode_frame

    table = np.asarray(blobs, float)
    tm = median_time(lambda: r._raster.render_message(0, table, 1, 2, 3, 4, 1), 2000)
    te = median_time(lambda: encode_frame(r._raster.render(bg, table, 65535.0), 1, 2, 3, 4, 1), 2000)
    print(f"drawing into the frame message (the same 3 blobs): {tm * 1e6:.0f} us; baseline, the whole frame drawn, "
          f"then encoded: {te * 1e6:.0f} us -> {te / tm:.1f}x")
    params = default_plant_params()
    plant = Plant(params, 50, np.pi)
    v = np.linspace(5, 9, 50)
    t_layer = median_time(lambda: plant.deposit_layer(v, 1), 50)
    real = 50 * np.pi / v.mean()
    print(f"plant: {t_layer * 1e3:.2f} ms per layer ({params.samples_per_segment} samples/segment, noise on); "
          f"baseline: the real layer takes {real:.0f} s -> {real / t_layer:.0f}x real time")


if __name__ == "__main__":
    main()
