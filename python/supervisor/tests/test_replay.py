"""`arcloop replay DIR` serves a recorded build on the live port: a Foxglove WebSocket client
(tests/_foxglove_client.py) gets the recording's channels and every message of them."""
from __future__ import annotations

import json
import subprocess
import sys

from mcap.reader import make_reader

from arcloop.live.foxglove_sink import TOPICS
from arcloop.util.netutil import free_tcp_port

from _foxglove_client import collect


def test_replay_serves_the_recording(watched_build):
    out, _, _, _ = watched_build
    with open(out / "build.mcap", "rb") as f:
        s = make_reader(f).get_summary()
    counts = {s.channels[cid].topic: n for cid, n in s.statistics.channel_message_counts.items()}
    total = sum(counts.values())
    port = free_tcp_port()
    proc = subprocess.Popen([sys.executable, "-m", "arcloop", "replay", str(out), "--live-port", str(port),
                             "--speed", "0", "--exit-at-end"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        got = collect(f"ws://127.0.0.1:{port}", until=lambda c: sum(len(v) for v in c.messages.values()) >= total,
                      timeout_s=30)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    assert json.loads(stdout.splitlines()[0])["port"] == port
    assert set(got.topics()) == set(counts)
    assert got.topics()[TOPICS["image"]]["schemaName"] == "foxglove.RawImage"
    assert {t: got.count(t) for t in counts} == counts
    assert [json.loads(m)["layer"] for m in got.messages[TOPICS["layer"]]] == [0, 1, 2]


def test_replay_refuses_a_folder_without_a_recording(tmp_path):
    r = subprocess.run([sys.executable, "-m", "arcloop", "replay", str(tmp_path), "--live-port", "0"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"arcloop replay: error: {tmp_path}: no recording here (no build.mcap; "
                                             f"a build that crashed leaves .build.mcap.tmp, readable with the mcap tools)"]
