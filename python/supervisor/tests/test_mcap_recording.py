"""The recording of a build (DIR/build.mcap), read back with the `mcap` reader: its channels and
schemas, message counts against the store and the decimation setting, a RawImage decoded from the
recording's own protobuf schema (with the `protobuf` package: nothing of foxglove-sdk is used to read)."""
from __future__ import annotations

import json
import sqlite3

import numpy as np
from mcap.reader import make_reader

from arcloop.live.foxglove_sink import TOPICS


def _decoder(schema):
    """A protobuf message class from an MCAP schema record (a serialized FileDescriptorSet)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def test_recording_reads_back_with_its_channels_and_counts(watched_build):
    out, _, summary, _ = watched_build
    rec = out / "build.mcap"
    assert summary["recording"] == str(rec) and rec.is_file()
    assert not list(out.glob(".*.mcap.tmp"))            # renamed in place: whole or absent
    with open(rec, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        topics = {c.topic: c for c in s.channels.values()}
        assert set(TOPICS.values()) <= set(topics)
        counts = {s.channels[cid].topic: n for cid, n in s.statistics.channel_message_counts.items()}
        assert s.schemas[topics[TOPICS["image"]].schema_id].name == "foxglove.RawImage"
        layers = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=[TOPICS["layer"]])]
    with sqlite3.connect(f"file:{out / 'build.sqlite'}?mode=ro", uri=True) as c:
        complete = c.execute("SELECT COUNT(*) FROM layers WHERE state = 'complete'").fetchone()[0]
        events = c.execute("SELECT COUNT(*) FROM events").fetchone()[0]
        stats = json.loads(c.execute("SELECT value FROM meta WHERE key = 'live_view'").fetchone()[0])
    assert counts[TOPICS["layer"]] == complete == 3 and [m["layer"] for m in layers] == [0, 1, 2]
    # the events from the live session's start on (the plan's "start" event comes before the cell opens)
    assert 0 < counts[TOPICS["events"]] <= events
    # decimation: the recorder sees the daemon's previews and keeps one in every 30 camera frames
    # (live.record_frame_every). The build set the previews to what it keeps: the live view at the
    # camera's pace in wall time (frame_every 1 x time scale 30 = 30) and the recording (30): one in 30.
    import yaml

    daemon = yaml.safe_load((out / "run" / "daemon_cell.yaml").read_text())["live"]
    assert (daemon["frame_every"], daemon["preview_every"]) == (30, 30)
    seen = stats["record"]["frames_seen"]
    assert counts[TOPICS["image"]] == stats["record"]["frames_sent"] == seen
    with sqlite3.connect(f"file:{out / 'build.sqlite'}?mode=ro", uri=True) as c:
        daemon_frames = json.loads(c.execute("SELECT value FROM meta WHERE key = 'daemon_stats'").fetchone()[0])
    # one preview per 30 frames the daemon took; the ring of the live feed may drop a few under load
    assert 0.8 * daemon_frames["frames_in"] / 30 <= seen <= daemon_frames["frames_in"] / 30 + 1
    assert counts[TOPICS["scene"]] >= 3 and counts[TOPICS["flame"]] > 100


def test_a_recorded_frame_decodes_to_the_camera_image(watched_build):
    out, _, _, _ = watched_build
    with open(out / "build.mcap", "rb") as f:
        reader = make_reader(f)
        schema, channel, message = next(reader.iter_messages(topics=[TOPICS["image"]]))
    RawImage = _decoder(schema)
    img = RawImage.FromString(message.data)
    assert (img.width, img.height, img.encoding) == (320, 240, "mono16") and img.step == 640
    px = np.frombuffer(img.data, dtype="<u2").reshape(img.height, img.width)
    assert px.max() > px.min()                            # a real IR frame, not a blank
    assert img.timestamp.seconds > 1_600_000_000              # wall-clock stamps: one timeline for every channel
