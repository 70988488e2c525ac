"""The live view of a real build: a Foxglove WebSocket client (tests/_foxglove_client.py, the
`websockets` package) watches a short twin build on 127.0.0.1 and a free port. Checks: the protocol,
the advertised channels and schemas, messages on each, and the layer messages against the build store
read with sqlite3."""
from __future__ import annotations

import json
import math
import sqlite3

from arcloop.live.foxglove_sink import TOPICS


def test_live_server_advertises_the_channels_and_streams_the_build(watched_build):
    out, got, summary, stderr = watched_build
    assert summary["outcome"] == "complete"
    assert got.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
    assert got.server_info and got.server_info["name"].startswith("arcloop")
    topics = got.topics()
    assert set(TOPICS.values()) <= set(topics)
    assert topics[TOPICS["image"]]["schemaName"] == "foxglove.RawImage"
    assert topics[TOPICS["image"]]["encoding"] == "protobuf"
    assert topics[TOPICS["scene"]]["schemaName"] == "foxglove.SceneUpdate"
    assert topics[TOPICS["annotations"]]["schemaName"] == "foxglove.ImageAnnotations"
    assert topics[TOPICS["layer"]]["encoding"] == "json"
    assert topics[TOPICS["layer"]]["schemaName"] == "arcloop.Layer"
    # messages arrive on every channel that a twin build feeds
    for key in ("image", "annotations", "scene", "layer", "flame", "status", "events", "robot"):
        assert got.count(TOPICS[key]) > 0, key
    assert got.count(TOPICS["layer"]) == 3
    # the twin's live view shows the camera at its pace in wall time (frame_every 1 x time scale 30: one frame
    # in 30, ~30 a wall second), not 30 x faster; a client may miss a few
    with sqlite3.connect(f"file:{out / 'build.sqlite'}?mode=ro", uri=True) as c:
        frames_in = json.loads(c.execute("SELECT value FROM meta WHERE key = 'daemon_stats'").fetchone()[0])["frames_in"]
    assert frames_in > 1500 and 0.5 * frames_in / 30 <= got.count(TOPICS["image"]) <= frames_in / 30 + 2
    assert "live view on ws://127.0.0.1:" in stderr


def test_layer_messages_match_the_store(watched_build):
    out, got, _, _ = watched_build
    layers = [json.loads(m) for m in got.messages[TOPICS["layer"]]]
    with sqlite3.connect(f"file:{out / 'build.sqlite'}?mode=ro", uri=True) as c:
        for msg in layers:
            rows = c.execute("SELECT segment, height_mm, error_mm, count FROM heights WHERE layer = ? ORDER BY segment",
                             (msg["layer"],)).fetchall()
            v_cmd = json.loads(c.execute("SELECT v_cmd FROM layers WHERE layer = ?", (msg["layer"],)).fetchone()[0])
            assert len(rows) == len(msg["error_mm"]) == len(msg["speed_mm_s"])
            for (k, h, e, n), mh, me, mn, mv, vs in zip(rows, msg["measured_height_mm"], msg["error_mm"],
                                                        msg["reading_count"], msg["speed_mm_s"], v_cmd):
                assert (h is None and mh is None) or math.isclose(h, mh, abs_tol=1e-9)
                assert (e is None and me is None) or math.isclose(e, me, abs_tol=1e-9)
                assert n == mn and math.isclose(mv, vs, abs_tol=1e-9)
    status = [json.loads(m) for m in got.messages[TOPICS["status"]]]
    assert status[-1]["state"] == "complete" and status[-1]["planned_layers"] == 3


def test_the_build_records_its_live_view_statistics(watched_build):
    out, _, _, _ = watched_build
    with sqlite3.connect(f"file:{out / 'build.sqlite'}?mode=ro", uri=True) as c:
        stats = json.loads(c.execute("SELECT value FROM meta WHERE key = 'live_view'").fetchone()[0])
    assert stats["observer_errors"] == 0 and stats["live"]["errors"] == 0 and stats["record"]["errors"] == 0
    assert stats["feed"]["frames"] > 0 and stats["feed"]["malformed"] == 0


def test_the_saved_layout_shows_only_published_topics():
    import re
    from pathlib import Path

    layout = Path(__file__).resolve().parents[3] / "config" / "foxglove" / "arcloop_layout.json"
    text = layout.read_text()
    json.loads(text)
    used = set(re.findall(r'"(/arcloop/[a-z/]+)', text))
    assert used and used <= set(TOPICS.values()), used - set(TOPICS.values())
