"""The twin's IR renderer: frames the lab's flame detector finds where the projection puts the arc,
the frame message layout shared with C++, and publishing over Zenoh on loopback."""
from __future__ import annotations

import time

import numpy as np
import pytest
from scipy import ndimage

from arcloop.bus import frames
from arcloop.twin.renderer import (A320_CX, A320_CY, A320_FX, A320_FY, FramePublisher, Renderer, RendererConfig,
                                   Scene, pinhole_projector)


def lab_tracker(img: np.ndarray) -> tuple[float, float] | None:
    """Independent reference: the lab's rule (docs/process.md, camera) with SciPy's labelling."""
    thr = max(10000.0, 0.8 * float(img.max()))
    lab, n = ndimage.label(img > thr)          # default structure: 4-connected
    best, best_mean = None, -1.0
    for k in range(1, n + 1):
        m = lab == k
        if m.sum() > 4:
            mean = float(img[m].mean())
            if mean > best_mean:
                best, best_mean = m, mean
    if best is None:
        return None
    rows, cols = np.nonzero(best)
    return float(cols.mean()), float(rows.mean())


def scene_at(rng, t_ns: int, arc_on: bool = True) -> Scene:
    """An arc point about 500 mm in front of the camera (as mounted), bead trailing to one side."""
    p = np.array([rng.uniform(-60, 60), rng.uniform(-40, 40), rng.uniform(450, 550)])
    d = np.linspace(1, 40, 20)
    trail = p[None, :] + np.c_[-d, 0.2 * d, np.zeros_like(d)]
    return Scene(t_ns=t_ns, arc_on=arc_on, p_C_arc=p, p_C_trail=trail, trail_distance_mm=d, hotness=1.0,
                 job_line=7, layer=2)


def test_the_core_rasterizer_draws_the_numpy_reference_frames():
    """The C++ drawing (arcloop.core.IrRasterizer) against the NumPy reference, frame by frame: the same
    random stream decides both (two renderers, one seed), the pixels agree within one count (an ulp of exp
    at a truncation edge), and almost all exactly. Spatter, trails, saturation and blobs off the frame."""
    cfg = RendererConfig(spatter_per_frame=3.0, core_peak_counts=60000.0)   # the core saturates too
    fast, ref = Renderer(cfg, seed=4, backend="core"), Renderer(cfg, seed=4, backend="python")
    assert fast.backend == "core" and ref.backend == "python"
    rng = np.random.default_rng(9)
    differing = total = saturated = 0
    for k in range(60):
        sc = scene_at(rng, k * 33_000_000, arc_on=k % 7 != 0)
        if k % 10 == 3:
            sc.p_C_arc = np.array([400.0, 0.0, 500.0])       # the arc off the frame: only its halo may land
        a, b = fast.render(sc), ref.render(sc)
        assert (a.flags, a.delivered, a.index) == (b.flags, b.delivered, b.index)
        d = np.abs(a.pixels.astype(np.int32) - b.pixels.astype(np.int32))
        assert a.pixels.dtype == np.uint16 and d.max() <= 1, (k, d.max())
        differing += int(np.count_nonzero(d))
        total += d.size
        saturated += int(np.count_nonzero(a.pixels == 65535))
    assert differing < 1e-3 * total, differing
    assert saturated > 0
    # the drawing itself, blob for blob, against the reference: including a blob with no Gaussian and a NaN one
    bg = ref._backgrounds[0]
    blobs = [(100.5, 80.25, 30000.0, 2.2, 3.0, 2500.0, 5.0, 4.0), (-3.0, 5.0, 900.0, 18.0, 10.0, 0.0, 1.0, 3.0),
             (319.0, 239.0, 70000.0, 0.5, 0.5, 0.0, 1.0, 3.0), (float("nan"), 3.0, 1e4, 1.0, 1.0, 0.0, 1.0, 3.0)]
    blobs64 = blobs[:3]
    got = fast.draw(bg, blobs)
    want = ref.draw(bg, blobs64)
    assert np.abs(got.astype(np.int32) - want.astype(np.int32)).max() <= 1
    assert got[239, 319] == 65535 and got[80, 100] > 30000


def test_the_core_decides_the_reference_frames_to_the_last_bit():
    """The core's per-frame decisions (core.IrScene.decide, arcloop/camera/ir_scene.h) against the renderer's
    reference (Renderer.decide) on the same uniforms: the same background, visibility, delivery and blob table,
    bit for bit, with every effect on (reflection, saturated flashes, heavy spatter), the arc and its mirror
    off the sensor, and a trail."""
    from arcloop import core
    import dataclasses

    from arcloop.twin.renderer import IR_SCENE_UNIFORMS

    cfg = RendererConfig(spatter_per_frame=4.0, reflection_fraction=0.3, saturation_probability=0.2,
                         arc_invisible_probability=0.1, dropout_probability=0.1, peak_jitter=0.2)
    ref = Renderer(cfg, seed=1, backend="python")
    # the core's parameters are the config's, all but the sensor's size and noise and the trail's glow (drawn
    # by Python: Renderer._trail_blobs)
    drawn_in_python = {"width", "height", "fps", "background_counts", "background_noise_counts", "glow_counts",
                       "glow_decay_mm", "glow_sigma_px"}
    assert set(core.IR_SCENE_FIELDS) == {f.name for f in dataclasses.fields(RendererConfig)} - drawn_in_python
    scene = core.IrScene(**{k: float(getattr(cfg, k)) for k in core.IR_SCENE_FIELDS})
    rng = np.random.default_rng(5)
    trail = [(150.0, 120.0, 900.0, 2.0, 2.0, 0.0, 1.0, 3.0), (152.0, 121.0, 700.0, 2.0, 2.0, 0.0, 1.0, 3.0)]
    seen = set()
    for k in range(400):
        uni = rng.random(IR_SCENE_UNIFORMS)
        u, v = rng.uniform(-20, 340), rng.uniform(-20, 260)
        if k % 13 == 0:
            u = float("nan")
        mu, mv = (u + 3.0, v + 9.0) if k % 3 else (float("nan"), float("nan"))
        hot, arc_on, tr = float(rng.uniform(-0.5, 3.0)), k % 5 != 0, trail if k % 4 == 0 else []
        want = ref.decide(uni, u, v, mu, mv, hot, arc_on, tr)
        got = scene.decide(uni, u, v, mu, mv, hot, arc_on, len(ref._backgrounds),
                           np.asarray(tr, float).reshape(-1, 8))
        assert got[:3] == want[:3], k
        np.testing.assert_array_equal(got[3], np.asarray(want[3], float).reshape(-1, 8))
        seen.add((want[1], want[2], len(want[3])))
    assert {vis for vis, _, _ in seen} == {True, False} and {d for _, d, _ in seen} == {True, False}
    assert max(n for _, _, n in seen) >= 9      # glow, trail, reflection, core and spatter in one frame
    with pytest.raises(ValueError, match="unknown parameter 'glow'"):
        core.IrScene(glow=1.0)
    with pytest.raises(ValueError, match=f"expected {IR_SCENE_UNIFORMS} values"):
        scene.decide(np.zeros(3), 1.0, 1.0, 0.0, 0.0, 1.0, True, 32, np.zeros((0, 8)))


def test_the_core_follows_the_config_changed_after_the_renderer_was_made():
    """A field of the renderer's config set later (a test or a fault turning an effect on or off) reaches the
    core's copy of the scene parameters: every frame dropped, then none, the reflection drawn once it is on."""
    cfg = RendererConfig()
    r = Renderer(cfg, seed=2, backend="core")
    sc = Scene(t_ns=1, arc_on=True, p_C_arc=np.array([0.0, 0.0, 500.0]), p_C_mirror=np.array([0.0, 8.0, 500.0]))
    assert sum(r.render(sc).delivered for _ in range(50)) > 40
    cfg.dropout_probability = 1.0
    assert not any(r.render(sc).delivered for _ in range(50))
    r.config = RendererConfig(dropout_probability=0.0, arc_invisible_probability=0.0, spatter_per_frame=0.0)
    frames_off = [r.render(sc) for _ in range(5)]
    assert all(f.delivered for f in frames_off)
    r.config.reflection_fraction = 0.5
    frames_on = [r.render(sc) for _ in range(5)]
    mirror_v = int(round(A320_CY + A320_FY * 8.0 / 500.0))
    u0 = int(round(A320_CX))
    assert all(f.pixels[mirror_v, u0] > g.pixels[mirror_v, u0] + 3000 for f, g in zip(frames_on, frames_off))


def test_the_frame_draws_have_their_distributions():
    """The per-frame uniforms' roles give the draws their distributions: the spatter count is Poisson (by
    inversion: scipy's quantile function at the same uniform), the flicker normal (Box-Muller: mean and spread
    of the core's peak), and the invisible-arc and dropout rates their probabilities."""
    from scipy import stats

    from arcloop.twin.renderer import IR_SCENE_MAX_SPATTER, IR_SCENE_UNIFORMS, poisson_by_inversion

    rng = np.random.default_rng(2)
    for lam in (0.8, 4.0):
        us = rng.random(4000)
        got = np.array([poisson_by_inversion(lam, float(x), IR_SCENE_MAX_SPATTER) for x in us])
        np.testing.assert_array_equal(got, stats.poisson.ppf(us, lam).clip(max=IR_SCENE_MAX_SPATTER))
    cfg = RendererConfig(peak_jitter=0.1, arc_invisible_probability=0.05, dropout_probability=0.02,
                         spatter_per_frame=0.0)
    r = Renderer(cfg, seed=3, backend="python")
    peaks, visible, delivered = [], 0, 0
    n = 20000
    for _ in range(n):
        _, vis, dlv, blobs = r.decide(r.rng.random(IR_SCENE_UNIFORMS), 160.0, 120.0, float("nan"),
                                      float("nan"), 1.0, True, [])
        visible += vis
        delivered += dlv
        if vis:
            peaks.append(blobs[-1][2])
    peaks = np.asarray(peaks) / cfg.core_peak_counts - 1.0
    assert abs(peaks.mean()) < 0.004 and abs(peaks.std() - 0.1) < 0.004
    assert stats.kstest(peaks / 0.1, "norm").pvalue > 1e-3
    assert abs(1 - visible / n - 0.05) < 0.006 and abs(1 - delivered / n - 0.02) < 0.004


def test_the_core_draws_into_the_frame_message():
    """The core's frame is drawn straight into its message: the message is the shared encoder's of the
    same pixels and header (what the reference renderer's frame encodes to), the pixels a read-only view."""
    cfg = RendererConfig(spatter_per_frame=2.0)
    fast, ref = Renderer(cfg, seed=11, backend="core"), Renderer(cfg, seed=11, backend="python")
    rng = np.random.default_rng(3)
    for k in range(12):
        sc = scene_at(rng, 1_000_000 + k * 33_000_000, arc_on=k % 5 != 0)
        a, b = fast.render(sc), ref.render(sc)
        assert a.encoded is not None and b.encoded is None
        assert not a.pixels.flags.writeable
        assert a.message() == frames.encode_frame(a.pixels, a.t_ns, a.index, a.job_line, a.layer, a.flags)
        header, px = frames.decode_frame(a.message())
        hb, pb = frames.decode_frame(b.message())
        assert (header.timestamp_ns, header.frame_index, header.job_line, header.layer, header.flags) == \
            (hb.timestamp_ns, hb.frame_index, hb.job_line, hb.layer, hb.flags)
        assert np.abs(px.astype(np.int32) - pb.astype(np.int32)).max() <= 1
    with pytest.raises(ValueError, match="background 32: 32 held"):
        fast._raster.render_message(32, np.zeros((0, 8)), 0, 0)
    with pytest.raises(ValueError, match="backgrounds: expected an \\(N, 240, 320\\)"):
        fast._raster.set_backgrounds(np.zeros((240, 320), np.float32))


def test_renderer_backend_errors():
    with pytest.raises(ValueError, match="backend must be one of"):
        Renderer(backend="gpu")
    core = Renderer(backend="core")
    with pytest.raises(ValueError, match="background: expected a \\(240, 320\\)"):
        core.draw(np.zeros((10, 10), np.float32), [])
    with pytest.raises(ValueError, match="blobs: expected an \\(N, 8\\) table"):
        core._raster.render(np.zeros((240, 320), np.float32), np.zeros((2, 3)), 65535.0)


def test_frames_are_a320_size_16_bit_and_timestamped():
    r = Renderer(seed=1)
    f = r.render(scene_at(np.random.default_rng(0), 123))
    assert f.pixels.shape == (240, 320) and f.pixels.dtype == np.uint16
    assert f.t_ns == 123 and f.index == 0 and r.render(scene_at(np.random.default_rng(0), 5)).index == 1
    frs = list(Renderer(RendererConfig(fps=25.0), seed=2).frames(lambda t: scene_at(np.random.default_rng(1), int(t * 1e9)), 2.0))
    assert len(frs) == 50
    assert np.allclose(np.diff([x.t_ns for x in frs]), 1e9 / 25.0, atol=1)


def test_tracker_centroid_lands_on_the_projected_arc():
    rng = np.random.default_rng(4)
    cfg = RendererConfig(arc_invisible_probability=0.0, dropout_probability=0.0, spatter_per_frame=3.0)
    r = Renderer(cfg, seed=5)
    proj = pinhole_projector()
    errs = []
    for k in range(60):
        s = scene_at(rng, k)
        f = r.render(s)
        c = lab_tracker(f.pixels.astype(float))
        assert c is not None
        uv = proj(s.p_C_arc[None, :])[0]
        # independent projection check: pinhole with the A320 intrinsics of docs/process.md, camera
        assert uv[0] == pytest.approx(A320_FX * s.p_C_arc[0] / s.p_C_arc[2] + A320_CX)
        assert uv[1] == pytest.approx(A320_FY * s.p_C_arc[1] / s.p_C_arc[2] + A320_CY)
        errs.append(np.hypot(c[0] - uv[0], c[1] - uv[1]))
    errs = np.array(errs)
    assert np.median(errs) < 0.35 and errs.max() < 1.0, errs


def _look_at_torch(view, core, p_T: np.ndarray, distance: float = 500.0, down_deg: float = 15.0):
    """Camera-robot joints that put the camera `distance` mm from p_T, looking at it `down_deg` down."""
    base = view.cell.X_WB("ma1440")[:3, 3]
    toward = base - p_T
    toward[2] = 0.0
    toward /= np.linalg.norm(toward)
    d = np.radians(down_deg)
    p_C = p_T + distance * (np.cos(d) * toward + np.array([0.0, 0.0, np.sin(d)]))
    z = (p_T - p_C) / np.linalg.norm(p_T - p_C)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.c_[x, y, z]
    X_WC[:3, 3] = p_C
    X_WF = X_WC @ np.linalg.inv(view.X_FC)
    q, info = core.inverse_kinematics(view.cell, "ma1440", X_WF, np.array([0.0, 0.3, 0.0, 0.0, -0.5, 0.0]),
                                      frame="flange")
    return np.asarray(q), info


def test_frames_from_joint_states_track_where_the_kinematics_put_the_arc():
    """Joint states -> kinematics -> camera model -> rendered frame -> the project's FlameTracker:
    the centroid lands on the projection of the torch TCP (the daemon's geometry)."""
    from arcloop import core
    from arcloop.config.cell import CameraConfig
    from arcloop.util.paths import REPO
    from arcloop.twin.renderer import CellCameraView, camera_model_from_cell, camera_model_projector

    cell = core.CellModel.from_urdf_file(str(REPO / "urdf" / "cell.urdf"))
    cam = camera_model_from_cell(CameraConfig())
    view = CellCameraView(cell, cam)
    renderer = Renderer(RendererConfig(arc_invisible_probability=0.0, dropout_probability=0.0),
                        projector=camera_model_projector(cam), seed=4)
    tracker = core.FlameTracker()
    rng = np.random.default_rng(2)
    q0 = np.array([0.0, 0.35, -0.25, 0.0, -0.9, 0.0])
    p_T0 = view.arc_point_W(q0)
    q_cam, info = _look_at_torch(view, core, p_T0)
    assert info["status"] == "solved", info
    errs = []
    for k in range(25):
        q = q0 + rng.uniform(-0.02, 0.02, 6)          # the torch moves; the camera stays
        s = view.scene(k * 33_000_000, q, q_cam, True)
        f = renderer.render(s)
        det = tracker.detect(f.pixels)
        assert det is not None
        uv = cam.project_world(view.X_WC(q_cam), view.arc_point_W(q))     # OpenCV's projection, independent
        assert uv is not None
        errs.append(np.hypot(det.u - uv[0], det.v - uv[1]))
    errs = np.array(errs)
    assert np.median(errs) < 0.5 and errs.max() < 1.5, errs
    # 500 mm away, looking 15 degrees down: the arc is near the image centre
    assert abs(uv[0] - 160) < 40 and abs(uv[1] - 120) < 40


def test_arc_off_dropouts_and_spatter():
    rng = np.random.default_rng(0)
    r = Renderer(RendererConfig(dropout_probability=0.05, arc_invisible_probability=0.05), seed=11)
    fr = [r.render(scene_at(rng, k)) for k in range(600)]
    dropped = sum(not f.delivered for f in fr)
    invisible = sum(not (f.flags & frames.FLAG_ARC_VISIBLE) for f in fr)
    assert 10 <= dropped <= 55 and 10 <= invisible <= 55
    for f in fr:
        if not f.flags & frames.FLAG_ARC_VISIBLE:
            # no arc: nothing above the tracker's 16-bit floor (spatter only flies with the arc)
            assert lab_tracker(f.pixels.astype(float)) is None
    off = r.render(scene_at(rng, 0, arc_on=False))
    assert off.flags == 0 and off.arc_uv is None and off.pixels.max() < 10000
    # spatter: small hot specks away from the arc in some frames, never taken as the flame
    spat = Renderer(RendererConfig(spatter_per_frame=4.0, arc_invisible_probability=0.0), seed=2)
    found = 0
    for k in range(30):
        s = scene_at(rng, k)
        f = spat.render(s)
        lab, n = ndimage.label(f.pixels > 10000)
        found += n > 1
    assert found >= 5


def test_frame_message_round_trip():
    rng = np.random.default_rng(1)
    px = rng.integers(0, 65535, size=(240, 320), dtype=np.uint16)
    msg = frames.encode_frame(px, timestamp_ns=1_700_000_000_123_456_789, frame_index=99, job_line=12, layer=4,
                              flags=frames.FLAG_ARC_ON)
    assert len(msg) == frames.HEADER_SIZE + 240 * 320 * 2 and msg[:4] == frames.MAGIC
    head, out = frames.decode_frame(msg)
    assert (head.width, head.height, head.dtype, head.flags, head.timestamp_ns, head.frame_index, head.job_line,
            head.layer, head.version, head.header_size) == (320, 240, frames.DTYPE_UINT16, frames.FLAG_ARC_ON,
                                                            1_700_000_000_123_456_789, 99, 12, 4, frames.VERSION,
                                                            frames.HEADER_SIZE)
    assert head.arc_on and not head.arc_visible
    np.testing.assert_array_equal(out, px)
    assert not out.flags.writeable  # a view of the immutable message, not a copy
    h8, p8 = frames.decode_frame(frames.encode_frame(px[:5, :7].astype(np.uint8), -5, 0))
    assert h8.dtype == frames.DTYPE_UINT8 and h8.timestamp_ns == -5 and h8.job_line == -1 and p8.shape == (5, 7)
    np.testing.assert_array_equal(p8, px[:5, :7].astype(np.uint8))
    strided = px[10:20:2, ::3]  # rows and columns not contiguous
    hs, ps = frames.decode_frame(bytearray(frames.encode_frame(strided, 0, 1, flags=0x1FF)))
    np.testing.assert_array_equal(ps, strided)
    assert hs.flags == 0xFF and hs.arc_on and hs.arc_visible


def test_frame_message_rejects_malformed():
    px = np.zeros((2, 3), np.uint16)
    msg = frames.encode_frame(px, 0, 0)
    assert len(msg) == 40 + 12
    with pytest.raises(frames.FrameError, match="shorter"):
        frames.decode_frame(msg[:10])
    with pytest.raises(frames.FrameError, match="does not match"):
        frames.decode_frame(msg + b"\0")
    with pytest.raises(frames.FrameError, match="version"):
        frames.decode_frame(msg[:4] + b"\x02\x00" + msg[6:])
    with pytest.raises(frames.FrameError, match="magic"):
        frames.decode_frame(b"XXXX" + msg[4:])
    with pytest.raises(frames.FrameError, match="dtype"):
        frames.decode_frame(msg[:12] + b"\x07" + msg[13:])
    with pytest.raises(frames.FrameError, match="uint16 or uint8"):
        frames.encode_frame(np.zeros((2, 2), np.float32), 0, 0)
    with pytest.raises(frames.FrameError, match="out of range"):
        frames.encode_frame(np.zeros((0, 3), np.uint16), 0, 0)


def test_frames_published_over_zenoh_on_loopback():
    from arcloop.bus.keys import Keys
    from arcloop.bus.session import open_session
    from arcloop.config.cell import ZenohConfig
    from arcloop.util.netutil import free_tcp_port

    port = free_tcp_port()
    a = open_session(ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
    b = open_session(ZenohConfig(mode="peer", connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
    try:
        got: list[bytes] = []
        sub = b.declare_subscriber(Keys("twintest").camera_frame, lambda s: got.append(s.payload.to_bytes()))
        time.sleep(0.5)
        rng = np.random.default_rng(0)
        r = Renderer(RendererConfig(dropout_probability=0.2), seed=8)
        with FramePublisher(a, "twintest", block=True) as pub:
            for k in range(30):
                pub.publish(r.render(scene_at(rng, k * 33_000_000)))
            deadline = time.monotonic() + 5
            while len(got) < pub.sent and time.monotonic() < deadline:
                time.sleep(0.02)
            assert pub.sent + pub.dropped == 30 and pub.dropped > 0
            assert len(got) == pub.sent
        idx = [frames.decode_frame(m)[0].frame_index for m in got]
        assert idx == sorted(idx) and len(set(idx)) == len(idx) and idx[-1] <= 29
        head, px = frames.decode_frame(got[0])
        assert px.shape == (240, 320) and head.job_line == 7 and head.layer == 2
        sub.undeclare()
    finally:
        b.close()
        a.close()


class _Declared:
    def __init__(self, sent: list | None = None) -> None:
        self.sent = sent

    def put(self, payload: bytes) -> None:
        self.sent.append(payload)

    def undeclare(self) -> None:
        pass


class _FakeSession:
    """The Zenoh calls of TwinCell.start, in process: published frames are kept."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def declare_publisher(self, key, **kw) -> _Declared:
        return _Declared(self.frames)

    def declare_queryable(self, key, cb) -> _Declared:
        return _Declared()

    def declare_subscriber(self, key, cb) -> _Declared:   # camera/control: no daemon here, the full rate
        return _Declared()

    def liveliness(self) -> _FakeSession:
        return self

    def declare_token(self, key) -> _Declared:
        return _Declared()


def test_twin_cell_camera_renders_at_the_frame_rate_of_controller_time():
    """A layer run on the twin cell: one frame per 1/fps of controller time while the jobs run, none
    skipped, the flame where the kinematics put the torch axis seen from where the layer's camera job
    (RB2) moved the MA1440, no flame before the arc strikes."""
    from _dx200_layer import camera_job_text
    from arcloop import core
    from arcloop.config.cell import load_cell_config
    from arcloop.config.process import load_process
    from arcloop.dx200.client import Dx200Client
    from arcloop.inform import WriterConfig, layer_job_from_plan, parse_job, write_layer_job
    from arcloop.plan import planner
    from arcloop.twin.cell import TwinCell, TwinSettings
    from arcloop.twin.plant import default_plant_params
    from arcloop.util.paths import REPO

    plan = planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))
    layer, fps = 5, 30.0
    session = _FakeSession()
    cfg = load_cell_config(REPO / "config/cell.yaml")
    # the ideal camera (camera_errors "none"): stamps are the controller's instants, the cell's camera the
    # configured one; the drawn chain is tested in test_camera_truth.py / test_camera_chain_e2e.py
    from arcloop.twin.camera_truth import draw_camera_truth

    cell = TwinCell(cfg, plan, default_plant_params(), session, None,
                    TwinSettings(time_scale=20.0, fps=fps, camera_truth=draw_camera_truth(cfg.camera, 0, "none")))
    rendered, samples = [], {}
    render = cell.renderer.render
    cell.renderer.render = lambda scene: rendered.append(render(scene)) or rendered[-1]
    cell.emu.on_progress(lambda p: samples.__setitem__(int(round(p.time_s * 1e9)), p.robot_q))
    written = write_layer_job(layer_job_from_plan(plan, layer), WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0))
    cell.start()
    try:
        c = Dx200Client("127.0.0.1", cell.emu.ports["command_port"], cell.emu.ports["ftp_port"], timeout_s=3.0)
        with c:
            for f, text in written.files.items():
                c.upload_job(f, text)
            cam_job = f"{plan.part_name.upper()}_C{layer:03d}"
            c.upload_job(cam_job, camera_job_text(cam_job, cell.camera_q[layer]))
            c.svon(True)
            c.start(cam_job)                                 # the camera robot goes to the layer's pose
            c.wait_until(lambda st: not st.running, timeout_s=60, period_s=0.05)
            c.start(written.main)
            c.wait_until(lambda st: not st.running, timeout_s=120, period_s=0.05)
        run_s = cell.emu.sim_time
        backend = cell.status()["renderer"]
    finally:
        cell.stop()
    assert backend == "core"                                  # the C++ rasterizer draws the twin's frames
    t = np.array([f.t_ns for f in rendered]) * 1e-9
    dt = cell.emu._clock.dt                                   # controller time per clock step
    assert len(rendered) == pytest.approx(run_s * fps, abs=2)
    assert np.all(np.abs(np.diff(t) - 1 / fps) <= dt + 1e-9), "one frame per 1/fps, none skipped"
    assert len(session.frames) == sum(f.delivered for f in rendered) == cell.frames_sent > 0.9 * len(rendered)
    # the flame lies on the torch axis as the kinematics put it, seen through the cell's camera
    job = parse_job(written.files[written.main + ".JBI"])
    arcon = next(i.index for i in job.instructions if i.op == "ARCON")
    arcof = next(i.index for i in job.instructions if i.op == "ARCOF")
    assert np.abs(cell.camera_q[layer] - cell.camera_q[0]).max() > 1e-3    # it had to move
    X_WC = np.asarray(core.forward_kinematics(cell.model, "ma1440", cell.camera_q[layer], "flange")) @ cell.X_FC
    tracker = core.FlameTracker()
    dist = []
    for f in rendered:
        welding = arcon < f.job_line < arcof
        assert bool(f.flags & frames.FLAG_ARC_ON) == welding, (f.job_line, f.flags)
        if not welding:
            continue
        if not f.flags & frames.FLAG_ARC_VISIBLE:
            continue
        X_WT = np.asarray(core.forward_kinematics(cell.model, "ma2010", samples[f.t_ns]))
        a, b = (np.asarray(cell.camera.project_world(X_WC, X_WT[:3, 3] + d * X_WT[:3, 2]), float) for d in (0, 20))
        det = tracker.detect(f.pixels)
        n = np.array([b[1] - a[1], a[0] - b[0]]) / np.linalg.norm(b - a)
        dist.append(abs(np.dot(np.array([det.u, det.v]) - a, n)))
    assert len(dist) > 0.8 * sum(bool(f.flags & frames.FLAG_ARC_ON) for f in rendered) > 0
    print(f"{len(rendered)} frames in {run_s:.1f} s, {len(dist)} with the flame: off the torch axis by "
          f"{np.median(dist):.3f} px (median), {np.max(dist):.3f} px (max)")
    assert np.median(dist) < 0.5 and np.max(dist) < 2.0, np.max(dist)
    first_on = next(k for k, f in enumerate(rendered) if f.flags & frames.FLAG_ARC_ON)
    assert first_on > 0 and all(f.job_line <= arcon for f in rendered[:first_on])
