"""The twin's GigE Vision camera (arcloop.twin.gv_feed + the C++ arcloop-gv-camera), read back by Aravis's
own client (the GObject bindings under Debian's python3: _gv_reader.py). Each scenario runs in a network
namespace of its own (_gv_probe.py, _private_network.py): GigE Vision fixes the control port, 3956."""
from __future__ import annotations

import time

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from arcloop.twin.cell import gv_camera_address, gv_link_mbps

HERE = Path(__file__).resolve().parent


def _program() -> Path | None:
    from arcloop.twin.gv_feed import gv_camera_executable

    try:
        return gv_camera_executable()
    except FileNotFoundError:
        return None


def _aravis_gi() -> bool:
    r = subprocess.run(["/usr/bin/python3", "-c", "import gi; gi.require_version('Aravis', '0.8')"],
                       capture_output=True)
    return r.returncode == 0


needs_program = pytest.mark.skipif(_program() is None, reason="arcloop-gv-camera not built")
needs_client = pytest.mark.skipif(not os.path.exists("/usr/bin/python3") or not _aravis_gi(),
                                  reason="no Aravis GObject bindings (gir1.2-aravis-0.8, python3-gi)")


def probe(*args: str, timeout_s: float = 90.0) -> dict:
    r = subprocess.run([sys.executable, str(HERE / "_gv_probe.py"), *args], capture_output=True, text=True,
                       timeout=timeout_s)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@needs_program
@needs_client
def test_every_frame_fed_is_read_back_once_with_its_timestamp_and_pixels():
    n = 900   # 1.5 s at the twin's rate: --time-scale 20 x 30 fps = 600 frames per wall second
    out = probe("feed", str(n), "600", "8192")
    assert out["ready"]["address"] == "127.0.0.1" and out["ready"]["gvcp_port"] == 3956
    assert out["hello"]["device_id"] == out["ready"]["device_id"] and out["streaming"]
    assert out["received"] == n and not out["extra"]
    assert out["indices"] == list(range(n))            # none dropped, none repeated, in order
    assert out["crc_ok"] == n and out["status_ok"] == n
    ids = out["frame_ids"]
    assert all(b == a + 1 for a, b in zip(ids, ids[1:]))
    feed = out["feed"]
    assert feed["frames_written"] == n and feed["frames_not_sent"] == 0
    assert out["final"]["frames_sent"] == n and out["final"]["frames_received"] == n


@needs_program
def test_the_feed_counts_what_it_could_not_send_and_the_camera_got_the_rest():
    out = probe("burst", "300", "4")
    feed, final = out["feed"], out["final"]
    assert out["accepted"] == feed["frames_queued"] and not out["after_stop"]
    assert feed["frames_queued"] + feed["not_sent"]["queue_full"] == 300
    assert feed["not_sent"]["queue_full"] > 0 and feed["not_sent"]["stopped"] == 1   # the send after stop()
    assert feed["frames_written"] == feed["frames_queued"] == final["frames_received"]
    assert final["frames_without_client"] == final["frames_received"] and final["frames_sent"] == 0
    assert not feed["running"]


@needs_program
def test_a_gvcp_port_taken_by_another_camera_is_a_clear_error():
    out = probe("port-taken")
    assert "exited with status 3" in out["error"]
    assert "127.0.0.1:3956" in out["stderr"] and "Address already in use" in out["stderr"]
    assert not out["running"]


@needs_program
@needs_client
def test_a_genicam_twin_cell_streams_what_it_publishes_over_gige_vision():
    out = probe("twin", "client")
    assert out["ports"]["gv_camera"] == {"address": "127.0.0.1", "device_id": "TWIN01", "gvcp_port": 3956}
    n = out["frames_sent"]
    assert n > 500
    assert len(out["zenoh_t"]) == n                      # the Zenoh publication stays for viewers
    # The same frames in order; the GigE Vision stamps are the host's CLOCK_MONOTONIC at render (a camera
    # clock runs at the host's rate; the daemon's HSES poll stamps the joints on the same clock), the Zenoh
    # ones the controller clock.
    assert len(out["gv_t"]) == n and all(b > a for a, b in zip(out["gv_t"], out["gv_t"][1:]))
    assert out["gv_t"][-1] <= time.monotonic_ns() and out["gv_t"][0] > time.monotonic_ns() - int(600e9)
    assert out["gv_status_ok"] == n
    gv = out["final_gv"]
    assert gv["frames_written"] == n and gv["frames_not_sent"] == 0
    assert gv["camera"]["frames_sent"] == n and not gv["running"]


def test_the_camera_address_and_link_rate_of_the_twin():
    assert gv_camera_address("127.0.0.1") == "127.0.0.1"
    assert gv_camera_address("TWIN01") == "127.0.0.1"
    assert gv_camera_address("192.168.0.9") == "127.0.0.1"    # loopback only
    assert gv_link_mbps(320, 240, 30.0, 1.0) == 1000.0         # a GigE link
    # 600 frames/s of 320 x 240 x 2 bytes need ~774 Mbit/s: twice that
    assert gv_link_mbps(320, 240, 30.0, 20.0) == pytest.approx(1548.288)


def test_one_twin_camera_per_address_a_second_build_waits_then_names_the_lock():
    # A lock of its own address (no build uses 127.0.0.99), so this test never waits on a real twin.
    from arcloop.twin.gv_feed import GvCameraError, GvcpLock

    first = GvcpLock("127.0.0.99").acquire()
    try:
        t0 = time.monotonic()
        with pytest.raises(GvCameraError, match=r"127\.0\.0\.99:3956.*arcloop-gvcp-127\.0\.0\.99\.lock"):
            GvcpLock("127.0.0.99", timeout_s=0.5).acquire()
        assert time.monotonic() - t0 >= 0.5                  # it waited before giving up
    finally:
        first.release()
    with GvcpLock("127.0.0.99", timeout_s=0.5):               # released: taken at once
        pass
