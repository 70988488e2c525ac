"""The daemon asks the camera on the bus (the twin's) for camera.source.idle_fps while no layer is armed and
for its full rate before it arms one (camera/control, docs/protocol.md). A real daemon process, a real Zenoh
session over loopback TLS, the layer armed over daemon/layer and ended by UDP state packets."""
from __future__ import annotations

import json
import socket
import time

import yaml
import zenoh

from arcloop import core
from arcloop.bus.keys import Keys
from arcloop.bus.session import get_json
from arcloop.daemon.process import DaemonProcess

LAYER = {"layer": 1, "job": "L001", "segment_lines": [["L001", 3]] * 4, "axis_point_mm": [0, 0, 0],
         "axis_dir": [0, 1, 0], "layer_angle_rad": 0.0, "base_thickness_mm": 4.0,
         "X_SP": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}


def _next_rate(sub, timeout_s: float) -> float | None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        s = sub.handler.try_recv()
        if s is not None:
            return float(json.loads(s.payload.to_bytes())["fps"])
        time.sleep(0.01)
    return None


def _wait_rate(sub, fps: float, timeout_s: float) -> list[float]:
    """The rates seen until ``fps`` comes (or the time is up)."""
    seen: list[float] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        r = _next_rate(sub, deadline - time.monotonic())
        if r is None:
            break
        seen.append(r)
        if r == fps:
            break
    return seen


def _packet(line: int, running: bool, clock: int) -> bytes:
    s = core.Dx200State()
    s.clock = clock
    s.job_line = line
    s.flags = (0x08 if running else 0) | 0x800
    return core.encode_dx200_state(s)


def test_idle_rate_between_layers_and_the_full_rate_for_an_armed_layer(cell_files, client_session):
    cfg = yaml.safe_load(cell_files["daemon"].read_text())
    cfg["camera"] = {"source": {"kind": "twin", "fps": 30.0, "idle_fps": 1.0}}
    cell_files["daemon"].write_text(yaml.safe_dump(cfg))
    keys = Keys(cell_files["cell"])
    sub = client_session.declare_subscriber(keys.camera_control, zenoh.handlers.FifoChannel(1024))
    try:
        with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session):
            assert 1.0 in _wait_rate(sub, 1.0, 5.0), "no idle rate before any layer"
            get_json(client_session, keys.daemon_layer, payload=LAYER)
            assert _wait_rate(sub, 30.0, 3.0)[-1:] == [30.0], "no full rate for the armed layer"
            # republished each second while the layer is armed: still the full rate (one or two in 1.6 s)
            again = _wait_rate(sub, 1.0, 1.6)
            assert again and set(again) == {30.0}, again
            port = get_json(client_session, keys.daemon_status)[0]["state_port"]
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
                clock = 1000
                for running in [True] * 5 + [False] * 5:   # the layer's job runs on its line, then ends
                    clock += 4
                    udp.sendto(_packet(3, running, clock), ("127.0.0.1", port))
                    time.sleep(0.01)
            assert _wait_rate(sub, 1.0, 3.0)[-1:] == [1.0], "not back to the idle rate after the layer"
            st = get_json(client_session, keys.daemon_status)[0]
            assert st["camera_rate"]["fps"] == 30.0 and st["camera_rate"]["idle_fps"] == 1.0
            assert st["camera_rate"]["changes"] == 3      # idle, full, idle
    finally:
        sub.undeclare()


def test_no_rate_control_without_idle_fps(cell_files, client_session):
    keys = Keys(cell_files["cell"])
    sub = client_session.declare_subscriber(keys.camera_control, zenoh.handlers.FifoChannel(64))
    try:
        with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session):
            get_json(client_session, keys.daemon_layer, payload=LAYER)
            assert _next_rate(sub, 1.5) is None
            assert get_json(client_session, keys.daemon_status)[0]["camera_rate"] is None
    finally:
        sub.undeclare()
