"""The cell's Zenoh streams into the build observer: camera frames, flame observations, robot states.

Subscribes with callbacks (run on Zenoh's threads); each callback decodes and hands the data to the
observer, which queues it (arcloop.live.observer.Queued) and returns: nothing here waits. A message
that does not decode is counted and skipped. On a real cell whose frames do not travel over Zenoh
(a GenICam source read by the daemon) there are no camera frames: the flame observations, the
heights and the scene still flow.
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from typing import Any

from arcloop.bus.frames import FrameError, decode_frame

log = logging.getLogger("arcloop.live.feed")


@dataclass
class FeedCounters:
    frames: int = 0
    flames: int = 0
    states: int = 0
    malformed: int = 0


class CellFeed:
    """Zenoh subscriptions on ``keys``' camera/frame, flame/observation and robot/state into ``observer``."""

    def __init__(self, session: Any, keys: Any, observer: Any, frames: bool = True) -> None:
        self.observer = observer
        self.counters = FeedCounters()
        self._subs: list[Any] = []
        if frames:
            self._subs.append(session.declare_subscriber(keys.camera_frame, self._on_frame))
        self._subs.append(session.declare_subscriber(keys.flame_observation, self._on_flame))
        self._subs.append(session.declare_subscriber(keys.robot_state, self._on_state))

    def _on_frame(self, sample: Any) -> None:
        try:
            header, pixels = decode_frame(sample.payload.to_bytes())
        except FrameError:
            self.counters.malformed += 1
            return
        self.counters.frames += 1
        self.observer.frame(header, pixels)

    def _json(self, sample: Any) -> dict | None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            msg = None
        if not isinstance(msg, dict):
            self.counters.malformed += 1
            return None
        return msg

    def _on_flame(self, sample: Any) -> None:
        msg = self._json(sample)
        if msg is not None:
            self.counters.flames += 1
            self.observer.flame(msg)

    def _on_state(self, sample: Any) -> None:
        msg = self._json(sample)
        if msg is not None:
            self.counters.states += 1
            self.observer.robot_state(msg)

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:   # the session may be closed already
                pass
        self._subs.clear()
