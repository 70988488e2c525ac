"""The daemon reads the DX200 UDP state stream and republishes it on arcloop/<cell>/robot/state."""
from __future__ import annotations

import json
import math
import socket
import time

import numpy as np
import zenoh

from arcloop import core
from arcloop.bus.keys import Keys
from arcloop.bus.session import get_json
from arcloop.daemon.process import DaemonProcess


def test_state_packets_reach_robot_state_and_bad_ones_are_counted(cell_files, client_session):
    keys = Keys(cell_files["cell"])
    sub = client_session.declare_subscriber(keys.robot_state, zenoh.handlers.FifoChannel(4096))
    try:
        with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session):
            port = get_json(client_session, keys.daemon_status)[0]["state_port"]
            assert port > 0
            q = np.radians([10.0, -20.0, 30.0, -40.0, 50.0, -60.0])
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
                udp.sendto(b"garbage", ("127.0.0.1", port))
                seen = None
                deadline = time.monotonic() + 10
                line = 0
                while seen is None and time.monotonic() < deadline:
                    line += 1
                    s = core.Dx200State()
                    s.clock = 1000 + line
                    s.job_line = line
                    s.flags = 0x08 | 0x800
                    s.robot1_deg_e4 = np.rint(np.degrees(q) * 1e4).astype(np.int32)
                    udp.sendto(core.encode_dx200_state(s), ("127.0.0.1", port))
                    time.sleep(0.01)
                    sample = sub.handler.try_recv()
                    while sample is not None:
                        seen = json.loads(sample.payload.to_bytes())
                        sample = sub.handler.try_recv()
            assert seen is not None, "no robot/state publication"
            assert seen["running"] is True and seen["servo_on"] is True
            assert 1 <= seen["job_line"] <= line and seen["clock"] == 1000 + seen["job_line"]
            np.testing.assert_allclose(seen["robot1_rad"], q, atol=math.radians(1e-4))
            status = get_json(client_session, keys.daemon_status)[0]
            assert status["state_bad_packets"] == 1
            assert status["state_packets"] >= 1
    finally:
        sub.undeclare()


def test_state_packets_from_another_address_than_the_controllers_are_dropped(cell_files, client_session):
    """The controller is at 127.0.0.2 in this config: our packets from 127.0.0.1 are a stranger's."""
    import yaml

    data = yaml.safe_load(cell_files["daemon"].read_text())
    data["controller"]["host"] = "127.0.0.2"
    cell_files["daemon"].write_text(yaml.safe_dump(data))
    keys = Keys(cell_files["cell"])
    with DaemonProcess(cell_files["daemon"], cell_files["cell"], client_session):
        port = get_json(client_session, keys.daemon_status)[0]["state_port"]
        s = core.Dx200State()
        s.flags = 0x08 | 0x800
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
            for k in range(500):
                s.clock = 1000 + k
                udp.sendto(core.encode_dx200_state(s), ("127.0.0.1", port))
                if k % 25 == 24:
                    time.sleep(0.005)   # stay within the receive buffer: every packet must be seen
        deadline = time.monotonic() + 5
        status = get_json(client_session, keys.daemon_status)[0]
        while status["state_foreign_packets"] < 500 and time.monotonic() < deadline:
            time.sleep(0.05)
            status = get_json(client_session, keys.daemon_status)[0]
        assert status["state_foreign_packets"] == 500
        assert status["state_packets"] == 0 and status["measurement"]["joint_states"] == 0
