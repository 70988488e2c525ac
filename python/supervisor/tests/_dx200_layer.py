"""A synthetic 48-segment circular layer for the DX200 tests.

The torch TCP of the MA2010 traces a horizontal circle of radius 25 mm (the bent tube's D = 50 mm)
with a constant orientation; joints come from the core's IK (urdf/cell.urdf, each point seeded from the
previous one). The chord of each segment is therefore known in closed form (2 r sin(pi / N)),
independent of the emulator's length function.
"""
from __future__ import annotations

import contextlib
import datetime as dt
import math
import threading
from collections.abc import Iterator

import numpy as np

from arcloop import core
from arcloop.inform import LayerJob
from arcloop.util.paths import URDF_DIR

RADIUS_MM = 25.0
SEED_Q = np.array([0.1, 0.35, -0.15, 0.05, -0.9, 0.1])


@contextlib.contextmanager
def state_packets() -> Iterator[tuple[int, list[tuple[int, bool]]]]:
    """A DX200 state-stream receiver on 127.0.0.1 (a free port): (its port, the (clock ms, running) of every
    packet received while the block runs); its thread is stopped and its socket closed after."""
    from arcloop.dx200.client import StateReceiver

    rx = StateReceiver("127.0.0.1", 0)
    packets: list[tuple[int, bool]] = []
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            s = rx.recv(0.05)
            if s is not None:
                packets.append((s.clock, s.running))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        yield rx.port, packets
    finally:
        stop.set()
        reader.join(5.0)
        rx.close()


def cell_model() -> core.CellModel:
    return core.CellModel.from_urdf_file(str(URDF_DIR / "cell.urdf"))


def torch_pose(model: core.CellModel, q: np.ndarray) -> np.ndarray:
    """X_WT: the torch TCP in the world (= the MA2010 base), 4x4 mm."""
    return np.asarray(core.forward_kinematics(model, "ma2010", np.asarray(q, float)))


def circle_targets(model: core.CellModel, n: int = 48, radius: float = RADIUS_MM) -> tuple[np.ndarray, np.ndarray]:
    X0 = torch_pose(model, SEED_Q)
    centre = X0[:3, 3] - np.array([radius, 0.0, 0.0])
    ang = np.linspace(0.0, 2 * math.pi, n + 1)
    pts = centre + radius * np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
    return pts, X0[:3, :3]


def circular_layer(n: int = 48, speeds: np.ndarray | None = None, name: str = "layer 7 bent tube",
                   station_turn: bool = False) -> tuple[LayerJob, np.ndarray]:
    """(LayerJob, TCP points [n+1, 3]). Speeds default to a smooth 6..12 mm/s profile."""
    model = cell_model()
    pts, R0 = circle_targets(model, n)
    qs, q = [], SEED_Q.copy()
    for p in pts:
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R0, p
        q, info = core.inverse_kinematics(model, "ma2010", X, q)
        assert info["status"] == "solved", info
        q = np.asarray(q, float)
        qs.append(q)
    robot_q = np.array(qs)
    k = np.arange(n + 1)
    station_q = np.stack([np.full(n + 1, 0.30), (2 * math.pi * k / n if station_turn else np.zeros(n + 1))], axis=1)
    if speeds is None:
        speeds = 9.0 + 3.0 * np.sin(2 * math.pi * np.arange(n) / n) - 0.04
    approach = robot_q[0] + np.array([0.0, -0.05, 0.05, 0.0, 0.0, 0.0])
    layer = LayerJob(name=name, robot_q=robot_q, station_q=station_q, speeds=np.asarray(speeds, float),
                     weld_condition=216, approach_robot_q=approach, retract_robot_q=approach,
                     date=dt.datetime(2026, 12, 13, 21, 5), comment="layer 7 of 106")
    return layer, pts


def camera_job_text(name: str, q_camera: np.ndarray, vj: float = 20.0) -> str:
    """A camera-robot job as the layer writer's companion job has it: ``///GROUP1 RB2``, one MOVJ of the
    MA1440 to ``q_camera`` (rad). Written here so the emulator's tests do not depend on the writer."""
    from arcloop.dx200 import constants as dx

    pulses = dx.rad_to_pulses(np.asarray(q_camera, float), "MA1440")
    lines = ["/JOB", f"//NAME {name}", "//POS", "///NPOS 1,0,0,0,0,0", "///TOOL 0", "///POSTYPE PULSE", "///PULSE",
             "C00000=" + ",".join(str(int(p)) for p in pulses), "//INST", "///DATE 2026/12/13 21:05", "///ATTR SC,RW",
             "///GROUP1 RB2", "NOP", f"MOVJ C00000 VJ={vj:.2f}", "END"]
    return "\r\n".join(lines) + "\r\n"
