"""Callback glue between the DX200 emulator and the twin's plant and camera.

(:class:`arcloop.twin.cell.TwinCell` is the twin cell of ``arcloop build --cell twin``; these two
small listeners are an event-driven alternative for it: reuse or drop.)

- :class:`TwinWelder` listens to the emulator's arc and segment events and, when a layer's job is
  done, deposits the layer on the plant with the speeds the controller actually drove (segment
  length / segment time of every arc-on linear move, in driving order, turned back to path order).
- :class:`TwinCamera` listens to the emulator's progress samples (joint states at the controller's
  clock) and renders and publishes a frame every 1/fps of controller time, drawn where the
  kinematics put the arc, with the job line that was running.

Both are plain callbacks (``emu.on_arc(welder.on_arc)``, ``emu.on_segment(welder.on_segment)``,
``emu.on_progress(camera.on_progress)``); they never block the emulator for long.
"""
from __future__ import annotations

import logging
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from arcloop.twin.plant import LayerResult, Plant
from arcloop.twin.renderer import CellCameraView, FramePublisher, Renderer

log = logging.getLogger("arcloop.twin.event_glue")

_LINEAR = ("MOVL", "SMOVL")


@dataclass
class DrivenSegment:
    line: int
    speed_mm_s: float       # length / time as driven (falls back to the commanded V)
    commanded_mm_s: float | None
    length_mm: float


class TwinWelder:
    """Records the arc-on linear moves of a layer and deposits them on the plant."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self._lock = threading.Lock()
        self._arc_on = False
        self._segments: list[DrivenSegment] = []

    def on_arc(self, ev) -> None:
        with self._lock:
            self._arc_on = bool(ev.on)

    def on_segment(self, ev) -> None:
        if ev.kind != "end" or ev.op not in _LINEAR:
            return
        with self._lock:
            if not self._arc_on:
                return
            v = ev.length_mm / ev.duration_s if ev.duration_s > 0 and ev.length_mm > 0 else float(ev.speed or 0.0)
            self._segments.append(DrivenSegment(int(ev.line), float(v), ev.speed, float(ev.length_mm)))

    @property
    def driven(self) -> list[DrivenSegment]:
        with self._lock:
            return list(self._segments)

    def finish_layer(self, direction: int, planned_surface_mm: np.ndarray | None = None,
                     pause_s: float = 0.0) -> LayerResult:
        """Deposits the recorded layer (driving order ``direction``) and clears the record.

        Raises ValueError if the arc-on moves do not match the plant's segments (the job was
        not one whole layer); nothing is deposited then.
        """
        with self._lock:
            segs, self._segments = self._segments, []
        n = self.plant.n_segments
        if len(segs) != n:
            raise ValueError(f"layer: {len(segs)} arc-on linear moves recorded, the part has {n} segments")
        v = np.array([s.speed_mm_s for s in segs], dtype=float)
        if direction == -1:
            v = v[::-1]
        if pause_s > 0:
            self.plant.cool(pause_s)
        return self.plant.deposit_layer(v, direction, planned_surface_mm=planned_surface_mm)


class TwinCamera:
    """Renders a frame every 1/fps of controller time from the emulator's progress samples."""

    def __init__(self, renderer: Renderer, view: CellCameraView, q_camera: np.ndarray,
                 publisher: FramePublisher | None = None, plant: Plant | None = None, trail_points: int = 30,
                 trail_spacing_mm: float = 1.5) -> None:
        self.renderer = renderer
        self.view = view
        self.q_camera = np.asarray(q_camera, float)
        self.publisher = publisher
        self.plant = plant
        self._trail: deque[np.ndarray] = deque(maxlen=trail_points)
        self._spacing = trail_spacing_mm
        self._next_t: float | None = None
        self.frames = 0
        self.last_frame = None

    def on_progress(self, sample) -> None:
        p_W = self.view.arc_point_W(sample.robot_q)
        if sample.arc_on and (not self._trail or np.linalg.norm(p_W - self._trail[0]) >= self._spacing):
            self._trail.appendleft(p_W)
        if not sample.arc_on:
            self._trail.clear()
        dt = 1.0 / self.renderer.config.fps
        if self._next_t is None:
            self._next_t = sample.time_s
        if sample.time_s + 1e-12 < self._next_t:
            return
        self._next_t += dt * max(1, int((sample.time_s - self._next_t) / dt) + 1)
        hot = self.plant.hotness if self.plant is not None else 1.0
        layer = self.plant.layers + 1 if self.plant is not None else -1
        scene = self.view.scene(int(round(sample.time_s * 1e9)), sample.robot_q, self.q_camera, sample.arc_on,
                                np.array(self._trail) if self._trail else None, hot, int(sample.line), layer)
        frame = self.renderer.render(scene)
        self.frames += 1
        self.last_frame = frame
        if self.publisher is not None:
            self.publisher.publish(frame)
