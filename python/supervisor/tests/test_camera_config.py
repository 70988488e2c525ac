"""The camera section of the cell config."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from arcloop.config import schema
from arcloop.config.cell import CellConfig, ConfigError, load_cell_config

REPO = Path(__file__).resolve().parents[3]


def test_repository_camera_config():
    cam = load_cell_config(REPO / "config" / "cell.yaml").camera
    assert (cam.width, cam.height) == (320, 240)
    assert cam.distortion == pytest.approx([-0.666, 21.50, 0.0124, 4.6e-5, -284.7])
    X = np.array(cam.hand_eye_matrix())
    assert np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3)) and np.isclose(np.linalg.det(X[:3, :3]), 1.0)
    assert cam.source.kind == "twin" and cam.source.bit_depth == 16


def test_camera_config_matches_the_urdf_camera_link():
    """config/cell.yaml's hand-eye equals the URDF's camera joint (one transform, two places)."""
    import xml.etree.ElementTree as ET

    cam = load_cell_config(REPO / "config" / "cell.yaml").camera
    joint = next(j for j in ET.parse(REPO / "urdf" / "cell.urdf").getroot().iter("joint")
                 if j.get("name") == "ma1440_joint_camera")
    origin = joint.find("origin")
    xyz = np.array([float(v) for v in origin.get("xyz").split()]) * 1000.0
    r, p, y = (float(v) for v in origin.get("rpy").split())
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    assert np.allclose(Rz @ Ry @ Rx, np.array(cam.hand_eye_rotation), atol=1e-9)
    assert np.allclose(xyz, cam.hand_eye_translation_mm, atol=1e-9)


@pytest.mark.parametrize("camera, message", [
    ({"distortion": [0, 0, 0]}, r"camera\.distortion: expected 5 values"),
    ({"hand_eye_rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}, r"camera\.hand_eye_rotation: not orthonormal"),
    ({"hand_eye_rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, r"determinant"),
    ({"hand_eye_translation_mm": [1, 2]}, r"hand_eye_translation_mm: expected 3"),
    ({"fx": 0}, r"camera\.fx: must be >="),
    ({"source": {"rotation_deg": 45}}, r"camera\.source\.rotation_deg: expected one of"),
    ({"source": {"kind": "usb"}}, r"camera\.source\.kind"),
    ({"lens": 1}, r"camera\.lens: unknown key"),
])
def test_camera_config_errors(camera, message):
    with pytest.raises(ConfigError, match=message):
        schema.from_mapping(CellConfig, {"camera": camera}, "c.yaml")


def test_camera_config_builds_the_core_camera_model():
    from arcloop import core

    cam = load_cell_config(REPO / "config" / "cell.yaml").camera
    model = core.CameraModel(fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy, distortion=cam.distortion,
                             width=cam.width, height=cam.height, X_FC=np.array(cam.hand_eye_matrix()))
    assert np.allclose(model.X_FC, np.array(cam.hand_eye_matrix()))
    ray = model.pixel_to_ray(cam.cx, cam.cy)
    assert np.allclose(ray, [0, 0, 1])


@pytest.mark.parametrize("override, match", [
    ({"camera": {"source": {"kind": "files", "uri": "/tmp", "idle_fps": 1.0}}},
     r"cell\.yaml: camera\.source\.idle_fps: only a twin source follows the daemon's rate, not files"),
    ({"camera": {"source": {"idle_fps": 40.0}}}, r"camera\.source\.idle_fps: expected at most fps \(30\), got 40"),
    ({"camera": {"source": {"idle_fps": 0.5}}},
     r"cell\.yaml: camera\.source\.idle_fps: 0\.5 Hz gives a frame every 2 s, but safety\.stream_timeout_s 2 s "
     r"needs at least two frames within it \(>= 1 Hz\)"),
    ({"camera": {"source": {"idle_fps": 2.0}}, "safety": {"stream_timeout_s": 0.5}},
     r"safety\.stream_timeout_s 0\.5 s needs at least two frames within it \(>= 4 Hz\)"),
])
def test_a_bad_idle_frame_rate_is_refused_naming_the_file_and_key(override, match):
    with pytest.raises(ConfigError, match=match):
        load_cell_config(REPO / "config" / "cell.yaml", override)


def test_the_repository_cell_streams_at_1_hz_between_layers():
    src = load_cell_config(REPO / "config" / "cell.yaml").camera.source
    assert (src.fps, src.idle_fps) == (30.0, 1.0)
    assert load_cell_config(REPO / "config" / "cells" / "twin_stock.yaml").camera.source.idle_fps == 0.0
