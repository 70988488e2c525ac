"""What the twin's camera-chain effects cost per frame: the frame drawn (C++ rasterizer) with the drawn scene
effects (reflection, saturated frames, spatter, flicker; arcloop.twin.camera_truth) against the ideal camera
(camera_errors "none": no effects), and the per-frame work the twin cell adds in Python (the reflection's
projection through the true CameraModel, the arc's wander, the stamp's jitter). CPU seconds per frame
(time.process_time), medians of repeated runs, next to the ideal camera's baseline measured in the same run."""
from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python" / "supervisor"))

from arcloop import core  # noqa: E402
from arcloop.config.cell import load_cell_config  # noqa: E402
from arcloop.twin.camera_truth import draw_camera_truth  # noqa: E402
from arcloop.twin.renderer import Renderer, RendererConfig, Scene  # noqa: E402
from arcloop.util.paths import CONFIG_DIR  # noqa: E402


def median_cpu(fn, n: int, repeats: int = 7) -> float:
    out = []
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(n):
            fn()
        out.append((time.process_time() - t) / n)
    return statistics.median(out)


def renderer_for(truth, camera_model) -> Renderer:
    fx = truth.scene

    def project(p_C: np.ndarray) -> np.ndarray:
        out = np.full((len(p_C), 2), np.nan)
        for k, p in enumerate(np.atleast_2d(p_C)):
            uv = camera_model.project(np.asarray(p, float))
            if uv is not None:
                out[k] = uv
        return out

    cfg = RendererConfig(spatter_per_frame=fx.spatter_per_frame, peak_jitter=fx.flicker,
                         reflection_fraction=fx.reflection, saturation_probability=fx.saturation_probability,
                         dropout_probability=fx.frame_drop,
                         arc_invisible_probability=0.0 if truth.camera_errors == "none" else 0.01)
    return Renderer(cfg, projector=project, seed=0, backend="core")


def main() -> None:
    cam = load_cell_config(CONFIG_DIR / "cell.yaml").camera
    p = np.array([10.0, 5.0, 500.0])
    rows = {}
    rng = np.random.default_rng(0)
    for name in ("none", "drawn"):
        truth = draw_camera_truth(cam, 0, name)
        t = truth.true
        model = core.CameraModel(fx=t.fx, fy=t.fy, cx=t.cx, cy=t.cy, distortion=list(t.distortion), width=cam.width,
                                 height=cam.height, X_FC=t.X_FC_array)
        r = renderer_for(truth, model)
        mirror = p + np.array([0.0, 3.0, 0.5]) if truth.scene.reflection > 0 else None
        state = [0.0]

        def scene_extra() -> None:   # what TwinCell._scene adds per frame for the chain
            if truth.scene.arc_wander_mm > 0:
                a = math.exp(-1.0 / (30.0 * truth.scene.arc_wander_corr_s))
                z = rng.standard_normal(2)
                state[0] = a * state[0] + truth.scene.arc_wander_mm * math.sqrt(1 - a * a) * float(z[0])
            if truth.scene.stamp_jitter_s > 0:
                float(rng.standard_normal())

        def frame() -> None:
            scene_extra()
            r.render(Scene(0, True, p, hotness=1.0, p_C_mirror=mirror)).message()

        rows[name] = median_cpu(frame, 300)
    base = rows["none"]
    print(f"per frame (CPU, median of 7 x 300 frames, C++ rasterizer, 320x240):")
    print(f"  ideal camera (camera_errors none, baseline): {base * 1e3:.3f} ms")
    print(f"  drawn chain and scene effects:               {rows['drawn'] * 1e3:.3f} ms "
          f"(+{(rows['drawn'] - base) * 1e3:.3f} ms, x{rows['drawn'] / base:.2f})")


if __name__ == "__main__":
    main()
