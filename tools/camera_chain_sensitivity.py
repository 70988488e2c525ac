"""Which camera-chain error makes which height error: the daemon's measurement (pixel -> ray -> the point on the
torch axis nearest it -> flattened height, docs/flame.md) of a flame point the twin draws through a TRUE camera
that differs from the configured one by one spread (arcloop.twin.camera_truth.CameraSpreads) at a time.

    python tools/camera_chain_sensitivity.py [PART.yaml]

Over the bent tube's layers 0, 25, 50, 75, 106 and segments 0, 12, 25, 37 (the plan's joints, the plan's
camera poses): per error, the mean height error (a constant, which the base layer's height-offset
calibration removes), what is left after it (the std over layers of each layer's mean less the base
layer's: the per-layer offset) and the std along the path within a layer. Prints a markdown table.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python" / "supervisor"))

from arcloop import core  # noqa: E402
from arcloop.config.cell import load_cell_config  # noqa: E402
from arcloop.config.process import load_process  # noqa: E402
from arcloop.plan import planner  # noqa: E402
from arcloop.twin.camera_truth import CameraSpreads, rotation_from_axis_angle  # noqa: E402
from arcloop.util.paths import CONFIG_DIR, REPO, repo_path  # noqa: E402

LAYERS = (0, 25, 50, 75, 106)
SEGMENTS = (0, 12, 25, 37)
ARC_OFFSET_MM = 1.5


def flame_point(plan, X_WT, X_WP, height):
    p_T, z_T = X_WT[:3, 3], X_WT[:3, 2]
    X_PW = np.linalg.inv(X_WP)
    s = 0.0
    for _ in range(30):
        pts = p_T[None, :] + (s + np.array([0.0, 1e-3, -1e-3]))[:, None] * z_T[None, :]
        f = plan.flatten_height(pts @ X_PW[:3, :3].T + X_PW[:3, 3]) - height
        if abs(f[0]) < 1e-9:
            break
        s -= f[0] / ((f[1] - f[2]) / 2e-3)
    return p_T + s * z_T


def measured_height(plan, cam, X_WC, X_WT, X_WP, uv):
    ray = cam.pixel_to_ray(float(uv[0]), float(uv[1]))
    d = X_WC[:3, :3] @ np.asarray(ray, float)
    o = X_WC[:3, 3]
    p_T, z = X_WT[:3, 3], X_WT[:3, 2]
    # the point on the torch axis nearest the ray
    w = p_T - o
    a, b, c, dd, e = z @ z, z @ d, d @ d, z @ w, d @ w
    t = (b * e - c * dd) / (a * c - b * b)
    p = p_T + t * z
    X_PW = np.linalg.inv(X_WP)
    return float(plan.flatten_height((X_PW[:3, :3] @ p + X_PW[:3, 3])[None, :])[0])


def model(cam, fx, fy, cx, cy, dist, X_FC):
    return core.CameraModel(fx=fx, fy=fy, cx=cx, cy=cy, distortion=list(dist), width=cam.width, height=cam.height,
                            X_FC=X_FC)


def main(argv: list[str]) -> int:
    part = Path(argv[0]) if argv else REPO / "config/parts/bent_tube_45.yaml"
    cfg = load_cell_config(CONFIG_DIR / "cell.yaml")
    cam = cfg.camera
    plan = planner.plan_part(planner.load_part(part), load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    cell = core.CellModel.from_urdf_file(str(repo_path(cfg.urdf)))
    X_SP = np.linalg.inv(core.forward_kinematics(cell, "d500b", np.asarray(plan.q_pos[0, 0], float))) @ \
        np.asarray(plan.X_WP[0], float)
    X_FC0 = np.asarray(cam.hand_eye_matrix(), float)
    configured = model(cam, cam.fx, cam.fy, cam.cx, cam.cy, cam.distortion, X_FC0)
    sp = CameraSpreads()
    k = np.asarray(cam.distortion, float)

    def he(w=(0, 0, 0), t=(0, 0, 0)):
        dX = np.eye(4)
        dX[:3, :3] = rotation_from_axis_angle(np.radians(np.asarray(w, float)))
        dX[:3, 3] = t
        return X_FC0 @ dX

    cases = {
        f"fx +{sp.focal_rel:.1%}": (cam.fx * (1 + sp.focal_rel), cam.fy, cam.cx, cam.cy, k, X_FC0),
        f"fy +{sp.focal_rel:.1%}": (cam.fx, cam.fy * (1 + sp.focal_rel), cam.cx, cam.cy, k, X_FC0),
        f"cx +{sp.principal_px} px": (cam.fx, cam.fy, cam.cx + sp.principal_px, cam.cy, k, X_FC0),
        f"cy +{sp.principal_px} px": (cam.fx, cam.fy, cam.cx, cam.cy + sp.principal_px, k, X_FC0),
        f"k1 +{sp.k1}": (cam.fx, cam.fy, cam.cx, cam.cy, k + np.array([sp.k1, 0, 0, 0, 0]), X_FC0),
        f"k2, k3 +{sp.k2_rel:.0%}": (cam.fx, cam.fy, cam.cx, cam.cy, k * np.array([1, 1 + sp.k2_rel, 1, 1, 1 + sp.k2_rel]),
                                     X_FC0),
        f"hand-eye rx +{sp.hand_eye_rotation_deg} deg": (cam.fx, cam.fy, cam.cx, cam.cy, k,
                                                         he(w=(sp.hand_eye_rotation_deg, 0, 0))),
        f"hand-eye ry +{sp.hand_eye_rotation_deg} deg": (cam.fx, cam.fy, cam.cx, cam.cy, k,
                                                         he(w=(0, sp.hand_eye_rotation_deg, 0))),
        f"hand-eye rz +{sp.hand_eye_rotation_deg} deg": (cam.fx, cam.fy, cam.cx, cam.cy, k,
                                                         he(w=(0, 0, sp.hand_eye_rotation_deg))),
        f"hand-eye tx +{sp.hand_eye_translation_mm} mm": (cam.fx, cam.fy, cam.cx, cam.cy, k,
                                                          he(t=(sp.hand_eye_translation_mm, 0, 0))),
        f"hand-eye ty +{sp.hand_eye_translation_mm} mm": (cam.fx, cam.fy, cam.cx, cam.cy, k,
                                                          he(t=(0, sp.hand_eye_translation_mm, 0))),
        f"hand-eye tz +{sp.hand_eye_translation_mm} mm": (cam.fx, cam.fy, cam.cx, cam.cy, k,
                                                          he(t=(0, 0, sp.hand_eye_translation_mm))),
    }
    print("| true camera differs by | mean height error (mm) | left after the base-layer calibration, "
          "std over layers (mm) | std along the path within a layer (mm) |")
    print("|---|---|---|---|")
    for name, (fx, fy, cx, cy, dist, X_FC) in cases.items():
        true = model(cam, fx, fy, cx, cy, dist, X_FC)
        err = np.zeros((len(LAYERS), len(SEGMENTS)))
        for i, L in enumerate(LAYERS):
            X_WF = core.forward_kinematics(cell, "ma1440", np.asarray(plan.q_camera[L], float), "flange")
            for j, s in enumerate(SEGMENTS):
                X_WT = core.forward_kinematics(cell, "ma2010", np.asarray(plan.q_robot[L, s], float))
                X_WP = core.forward_kinematics(cell, "d500b", np.asarray(plan.q_pos[L, s], float)) @ X_SP
                h = float(plan.h_d[L, s]) + ARC_OFFSET_MM
                uv = true.project_world(X_WF @ X_FC, flame_point(plan, X_WT, X_WP, h))
                err[i, j] = measured_height(plan, configured, X_WF @ X_FC0, X_WT, X_WP, uv) - h
        per_layer = err.mean(axis=1)
        left = per_layer[1:] - per_layer[0]
        print(f"| {name} | {err.mean():+.3f} | {np.sqrt(np.mean(left ** 2)):.3f} | {err.std(axis=1).mean():.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
