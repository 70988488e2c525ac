"""The live view's guarantees without a build: a sink that raises or hangs never reaches the caller
(errors and drops counted), a taken port leaves the build recorded, and the session's recording is
whole and readable after close. Fake layers go through the real publisher into a real MCAP file."""
from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
from mcap.reader import make_reader

from arcloop.config.cell import LiveConfig
from arcloop.live.foxglove_sink import TOPICS, error_colour, quat_from_matrix
from arcloop.live.observer import BuildInfo, Guarded, LayerView, Queued
from arcloop.live.session import LiveOptions, LiveSession


class _Raises:
    def layer_done(self, view):
        raise RuntimeError("boom")

    def event(self, kind, message, layer):
        raise ValueError("bad")


class _Hangs:
    def __init__(self) -> None:
        self.release = threading.Event()
        self.frames = 0

    def frame(self, header, pixels):
        self.release.wait(10)
        self.frames += 1


def test_a_raising_observer_is_counted_not_raised():
    g = Guarded([_Raises()])
    for _ in range(3):
        g.layer_done(None)
    g.event("pause", "x", 1)
    assert g.counters.errors == 4
    assert g.counters.errors_by_kind == {"layer_done: RuntimeError": 3, "event: ValueError": 1}


def test_a_hanging_sink_drops_frames_and_never_blocks_the_caller():
    sink = _Hangs()
    q = Queued(sink, "test", maxsize=8)
    t0 = time.monotonic()
    for i in range(500):
        q.frame(i, None)
    assert time.monotonic() - t0 < 0.5                 # the caller never waited on the sink
    assert q.counters.dropped >= 500 - 9
    sink.release.set()
    q.close()
    assert sink.frames == 500 - q.counters.dropped


def test_frames_are_decimated_before_the_queue():
    class Count:
        n = 0

        def frame(self, h, p):
            Count.n += 1
    q = Queued(Count(), "dec", maxsize=1000, frame_every=7)
    for i in range(70):
        q.frame(i, None)
    q.close()
    assert Count.n == 10 and q.frames_seen == 70


def _info(L: int = 2, N: int = 8) -> BuildInfo:
    ang = np.linspace(0, 2 * np.pi, N, endpoint=False)
    pts = np.stack([np.stack([25 * np.cos(ang), 25 * np.sin(ang), np.full(N, 4.0 + 1.5 * i)], 1) for i in range(L)])
    X = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (L, N, 1, 1))
    X[:, :, :3, 3] = pts
    return BuildInfo(part="fake", mode="closed", planned_layers=L, n_segments=N, out="x", segment_points_P=pts,
                     segment_normals_P=np.tile([0.0, 0.0, 1.0], (L, N, 1)), X_PT=X,
                     X_PC=np.tile(np.eye(4), (L, 1, 1)), error_scale_mm=0.8)


def _view(i: int, N: int = 8) -> LayerView:
    e = np.linspace(-0.5, 0.5, N)
    e[3] = np.nan
    return LayerView(layer=i, direction=1 if i % 2 == 0 else -1, h_d=np.full(N, 4.0 + 1.5 * i), h=4.0 + 1.5 * i + e,
                     e=e, v=np.full(N, 7.0), dh_target=np.full(N, 1.5), count=np.full(N, 10), spread=np.full(N, 0.1),
                     rmse_mm=0.3, missing=1)


def test_a_taken_port_leaves_the_build_recorded(tmp_path):
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen(1)
    port = blocker.getsockname()[1]
    try:
        sess = LiveSession.start(tmp_path, LiveConfig(port=port), LiveOptions())
        try:
            assert sess.server is None and sess.url is None and "live" not in sess.queues
            obs = sess.observer
            obs.build_started(_info())
            for i in range(2):
                obs.layer_done(_view(i))
                obs.status({"layer": i, "rmse_mm": 0.3})
            obs.event("pause", "layer 1: the daemon is gone", 1)
            obs.flame({"t": 1.0, "frame": 5, "layer": 1, "status": 2, "u": 100.0, "v": 80.0, "height_mm": 5.5,
                       "segment": 3})
            obs.build_finished("paused")
        finally:
            stats = sess.close()
    finally:
        blocker.close()
    rec = tmp_path / "build.mcap"
    assert stats["recording_bytes"] == rec.stat().st_size and not (tmp_path / ".build.mcap.tmp").exists()
    with open(rec, "rb") as f:
        reader = make_reader(f)
        msgs: dict[str, list] = {}
        for _, ch, m in reader.iter_messages():
            msgs.setdefault(ch.topic, []).append(m.data)
    layers = [json.loads(d) for d in msgs[TOPICS["layer"]]]
    assert [m["layer"] for m in layers] == [0, 1] and layers[0]["error_mm"][3] is None
    assert json.loads(msgs[TOPICS["status"]][-1])["state"] == "paused"
    assert len(msgs[TOPICS["events"]]) == 1 and len(msgs[TOPICS["scene"]]) == 3   # 2 parts + 1 torch
    assert stats["record"]["errors"] == 0
    # a second session in the same folder (a resume) records beside the first; a crashed run's .tmp is kept
    sess = LiveSession.start(tmp_path, LiveConfig(enabled=False))
    sess.close()
    assert (tmp_path / "build.resume1.mcap").is_file()
    (tmp_path / ".build.resume2.mcap.tmp").write_bytes(b"partial")
    sess = LiveSession.start(tmp_path, LiveConfig(enabled=False))
    sess.close()
    assert (tmp_path / ".build.resume2.mcap.tmp").read_bytes() == b"partial"
    assert (tmp_path / "build.resume3.mcap").is_file()


def test_colours_and_quaternions():
    assert error_colour(0.0, 1.0) == (1.0, 1.0, 1.0)
    assert error_colour(5.0, 1.0) == (1.0, 0.0, 0.0) and error_colour(-5.0, 1.0) == (0.0, 0.0, 1.0)
    assert error_colour(float("nan"), 1.0) == (0.55, 0.55, 0.55)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        R = q * np.sign(np.linalg.det(q))
        x, y, z, w = quat_from_matrix(R)
        R2 = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                       [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                       [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(R, R2, atol=1e-9)


def test_the_daemon_previews_follow_what_the_build_keeps():
    """The preview decimation a build asks of the daemon: every frame its consumers keep (the gcd of the live
    view's and the recording's keep-every-Ns), never fewer previews than live.preview_every allows."""
    cfg = LiveConfig()                                   # frame_every 1, record_frame_every 30, preview_every 3
    assert cfg.preview_every_for(live_view=True, record=True) == 3
    assert cfg.preview_every_for(live_view=False, record=True) == 30
    assert cfg.preview_every_for(live_view=False, record=False) == 3   # nobody subscribes: as configured
    assert LiveConfig(frame_every=20, record_frame_every=30).preview_every_for(True, True) == 10
    assert LiveConfig(frame_every=20, record_frame_every=0).preview_every_for(True, True) == 20
    assert LiveConfig(preview_every=0).preview_every_for(False, True) == 0   # every frame on camera/frame
    assert LiveConfig(preview_every=5, frame_every=2).preview_every_for(True, False) == 5
    assert LiveOptions(enabled=False).preview_every(cfg) == 30
    assert LiveOptions(enabled=False, record=False).preview_every(cfg) == 3
    assert LiveOptions().preview_every(cfg) == 3 and LiveOptions().preview_every(LiveConfig(enabled=False)) == 30
    # what the recording then keeps of the previews is one in record_frame_every camera frames
    s = LiveConfig(preview_every=cfg.preview_every_for(False, True))
    assert s.every(s.record_frame_every) == 1


def test_the_part_scene_makes_each_layer_ring_once():
    """Each layer_done logs the whole part; a layer's ring is made once and made again only for a new view of
    that layer (a layer welded again), each equal to the ring made from its view alone."""
    import foxglove

    from arcloop.live.foxglove_sink import FoxglovePublisher

    pub = FoxglovePublisher(foxglove.Context())
    logged = []

    class Scene:
        def log(self, msg, log_time=None):
            logged.append(msg)

    pub.ch_scene = Scene()
    info = _info(3)
    pub.build_started(info)
    pub.layer_done(_view(0))
    pub.layer_done(_view(1))
    ring0, ring1 = pub._part_lines[0][1], pub._part_lines[1][1]
    again = _view(0)
    again.e = again.e + 0.2
    pub.layer_done(again)
    assert len(logged) == 3
    assert pub._part_lines[1][1] is ring1                        # not made again
    same = lambda a, b: repr(a) == repr(b)   # noqa: E731 - the SDK's messages compare by identity; repr is their content
    assert same(pub._part_lines[0][1], FoxglovePublisher._layer_ring(info, 0, again)) and not same(pub._part_lines[0][1], ring0)
    assert same(ring1, FoxglovePublisher._layer_ring(info, 1, _view(1)))
