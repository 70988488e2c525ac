"""arcloop.core flame bindings: numpy in/out, ValueError on bad frames, and agreement with the
lab's method written independently in NumPy + OpenCV-Python (the benchmark's baseline)."""
from __future__ import annotations

import csv
import math

import cv2
import numpy as np
import pytest

from arcloop import core
from conftest import FIXTURES

FRAMES = FIXTURES / "ir_frames" / "aluminium"


def lab_method(frame: np.ndarray, floor: float) -> tuple[float, float] | None:
    """docs/process.md, camera, as the lab ran it (NumPy + OpenCV-Python)."""
    thr = max(floor, 0.8 * float(frame.max()))
    mask = (frame > thr).astype(np.uint8)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=4)
    best, best_mean = None, -1.0
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] > 4:
            mean = float(frame[labels == i].mean())
            if mean > best_mean:
                best, best_mean = i, mean
    return None if best is None else (float(centroids[best, 0]), float(centroids[best, 1]))


def boxes() -> list[dict]:
    with open(FRAMES / "torch_boxes.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_real_frames_match_the_lab_method_and_land_below_the_nozzle():
    tracker = core.FlameTracker()
    rows = boxes()
    assert len(rows) == 50
    for row in rows:
        frame = cv2.imread(str(FRAMES / row["frame"]), cv2.IMREAD_UNCHANGED)
        assert frame.dtype == np.uint8
        tracker.reset()
        d = tracker.detect(frame)
        assert d is not None, row["frame"]
        ref = lab_method(frame, floor=128)
        assert ref is not None
        assert d.u == pytest.approx(ref[0], abs=1e-9) and d.v == pytest.approx(ref[1], abs=1e-9), row["frame"]
        du, dv = d.u - float(row["nozzle_bottom_u"]), d.v - float(row["nozzle_bottom_v"])
        assert abs(du) <= 6 and 5 <= dv <= 32, (row["frame"], du, dv)
        x, y, w, h = d.bbox
        assert x <= d.u < x + w and y <= d.v < y + h
        assert d.area > 4 and 0 < d.mean_intensity <= 255


def synthetic(h: int, w: int, u: float, v: float, seed: int, arc: bool = True) -> np.ndarray:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    img = 6000 + rng.normal(0, 150, (h, w))
    if arc:
        img += 40000 * np.exp(-0.5 * (((xx - u) / 6) ** 2 + ((yy - v) / 9) ** 2))
    return np.clip(np.rint(img), 0, 65535).astype(np.uint16)


def test_synthetic_16bit_agrees_with_the_lab_method():
    tracker = core.FlameTracker(roi_tracking=False)
    for k in range(10):
        u, v = 50 + 21.3 * k, 40 + 13.7 * k
        frame = synthetic(240, 320, u, v, k)
        d = tracker.detect(frame)
        ref = lab_method(frame, floor=10000)
        assert d is not None and ref is not None
        assert (d.u, d.v) == pytest.approx(ref, abs=1e-9)
        assert math.hypot(d.u - u, d.v - v) < 0.3
    assert tracker.detect(synthetic(240, 320, 0, 0, 99, arc=False)) is None
    assert tracker.detect(np.zeros((240, 320), np.uint16)) is None
    assert tracker.detect(np.full((240, 320), 65535, np.uint16)) is None


def test_views_and_bad_frames():
    tracker = core.FlameTracker(rule="largest_area", centroid="intensity_weighted")
    frame = synthetic(512, 640, 300.2, 200.7, 1)
    d = tracker.detect(frame)
    assert d is not None and math.hypot(d.u - 300.2, d.v - 200.7) < 0.1
    # A strided view (every other column) is copied, a row/column slice is used in place.
    d2 = tracker.detect(frame[:, ::2])
    assert d2 is not None and d2.u == pytest.approx(150.1, abs=0.3)
    d3 = core.FlameTracker().detect(frame[100:300, 200:400])
    assert d3 is not None and d3.v == pytest.approx(100.7, abs=0.2)
    for bad in (frame.astype(np.float32), frame.astype(np.int32), frame[None], np.zeros((0, 4), np.uint16),
                np.zeros((513, 640), np.uint16), np.zeros((10, 10, 3), np.uint8)):
        with pytest.raises(ValueError):
            tracker.detect(bad)
    with pytest.raises(ValueError):
        core.FlameTracker(rule="mean")
    with pytest.raises(ValueError):
        core.FlameTracker(ratio=1.5)
    with pytest.raises(TypeError):
        core.FlameTracker(no_such_option=1)
    assert tracker.stats["frames"] == 2


def robust_mean(h: np.ndarray, k: float = 3.0, min_scale: float = 0.05, min_count: int = 5):
    """The documented rule of SegmentAggregator, in NumPy."""
    med = np.median(h)
    mad = np.median(np.abs(h - med))
    keep = np.abs(h - med) <= k * max(1.4826 * mad, min_scale)
    if keep.sum() < min_count:
        return math.nan, int(keep.sum())
    return float(h[keep].mean()), int(keep.sum())


def test_segment_aggregator_matches_numpy_on_real_tracks():
    data = np.genfromtxt(FIXTURES / "flame_tracks" / "hot_streaming_layers_0_1_50.csv", delimiter=",", names=True)
    for layer in (0, 1, 50):
        sel = data["layer"] == layer
        seg = data["job_line"][sel].astype(int)
        z = data["z_mm"][sel]
        agg = core.SegmentAggregator(49)
        assert agg.add_many(seg, z) == sel.sum()
        out = agg.finish()
        for s in out:
            h = z[seg == s.segment]
            if h.size == 0:
                assert s.missing and math.isnan(s.height) and s.count == 0
                continue
            ref, kept = robust_mean(h)
            assert s.count == kept and s.total == h.size
            if math.isnan(ref):
                assert s.missing and math.isnan(s.height)
            else:
                assert not s.missing and s.height == pytest.approx(ref, abs=1e-9)
    # the last layer's heights calibrate an offset against a flat 80 mm plan: numpy's median of the readings
    measured = np.array([s.height for s in out])
    cal = core.calibrate_height_offset(measured, np.full(measured.size, 80.0))
    assert cal.ok and cal.segments == sum(not s.missing for s in out) and cal.spread_mm >= 0
    assert cal.offset_mm == pytest.approx(np.nanmedian(measured - 80.0), abs=1e-12)


def test_segment_aggregator_quality_gate_follows_the_steady_miss():
    """CH-like layer: every ray misses the torch axis by ~2.5 mm (over max_quality 2 mm); the gate moves to
    median + quality_excess, so the heights stay, and a 5 mm miss is still poor."""
    n, per = 4, 12
    seg = np.repeat(np.arange(n), per)
    z = 8.0 + seg + 0.01 * np.tile(np.arange(per), n)
    q = 2.5 + 0.05 * np.cos(np.arange(n * per))
    agg = core.SegmentAggregator(n)
    assert agg.add_many(seg, z, q) == n * per
    agg.add(2, 40.0, 5.0)
    summary = agg.summary()
    q50 = np.median(np.append(q, 5.0))  # over every stored observation, the far miss included
    assert summary.quality_median_mm == pytest.approx(q50, abs=1e-12)
    assert summary.quality_gate_mm == pytest.approx(q50 + 1.0, abs=1e-12)
    assert summary.observations == n * per + 1 and summary.poor == 1
    out = agg.finish()
    assert [s.poor for s in out] == [0, 0, 1, 0]
    for s in out:
        assert not s.missing and s.count == per
        assert s.height == pytest.approx(z[seg == s.segment].mean(), abs=1e-12)
    # quality_excess is passed through: a 0.01 mm excess drops what misses by more than median + 0.01 mm
    tight = core.SegmentAggregator(n, max_quality=1.0, quality_excess=0.01)
    tight.add_many(seg, z, q)
    dropped = int((q > np.median(q) + 0.01).sum())
    assert 0 < dropped < q.size and sum(s.poor for s in tight.finish()) == dropped == tight.summary().poor
    with pytest.raises(ValueError, match="quality_excess"):
        core.SegmentAggregator(n, quality_excess=0.0)


def test_height_offset_calibration_binding():
    """What Build does with the base layer: median(measured - planned) over the segments with a reading."""
    planned = np.array([4.0, 4.5, 5.0, 5.5, 6.0])
    measured = planned + np.array([0.3, np.nan, 0.1, 0.2, 0.6])
    cal = core.calibrate_height_offset(measured, planned)
    assert cal.ok and cal.segments == 4 and cal.offset_mm == pytest.approx(0.25, abs=1e-12)
    few = core.calibrate_height_offset([1.0, np.nan, 2.0], [0.0, 0.0, 0.0])
    assert not few.ok and few.offset_mm == 0.0 and few.segments == 2
    assert core.calibrate_height_offset([1.0, np.nan, 2.0], [0.0, 0.0, 0.0], min_segments=2).offset_mm == 1.5
    with pytest.raises(ValueError, match="2 planned"):
        core.calibrate_height_offset(measured, planned[:2])


def test_camera_model_against_cv2():
    cam = core.CameraModel(fx=749.40, fy=751.47, cx=159.93, cy=146.52,
                           distortion=[-0.666, 21.50, 0.0124, 4.6e-5, -284.7], width=320, height=240)
    K = np.array([[749.40, 0, 159.93], [0, 751.47, 146.52], [0, 0, 1]])
    D = np.array([-0.666, 21.50, 0.0124, 4.6e-5, -284.7])
    pts = np.array([[10.0, -20.0, 480.0], [-40.0, 30.0, 520.0], [0.0, 0.0, 500.0]])
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, D)
    for p, r in zip(pts, ref[:, 0, :]):
        uv = cam.project(p)
        assert uv == pytest.approx(r, abs=1e-6)
        ray = cam.pixel_to_ray(*uv)
        assert np.allclose(ray, p / np.linalg.norm(p), atol=1e-9)
    many = cam.project_points(np.vstack([pts, [[0.0, 0.0, -5.0]]]))
    assert many.shape == (4, 2) and np.allclose(many[:3], ref[:, 0, :], atol=1e-6) and np.isnan(many[3]).all()
    assert cam.pixel_to_ray(0.0, 0.0) is None  # beyond the calibration's fold
    assert cam.project(np.array([0.0, 0.0, -1.0])) is None
    # Height geometry from poses: camera looking along +x at a vertical torch axis 500 mm away.
    X_WC = np.eye(4)
    X_WC[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    X_WT = np.eye(4)
    X_WT[:3, :3] = [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]
    X_WT[:3, 3] = [500, 0, 0]
    uv = cam.project(np.array([0.0, 10.0, 500.0]))
    r = core.estimate_height(cam, uv[0], uv[1], X_WT, X_WC, np.eye(4), base_thickness=4.0)
    assert r["status"] == "ok" and r["height"] == pytest.approx(-14.0, abs=1e-6)
