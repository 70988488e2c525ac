"""The cell's Zenoh streams into the build observer: camera frames (the daemon's previews, one in
``live.preview_every``), flame observations, robot states.

Each subscription has a ring buffer (``zenoh.handlers.RingChannel``: when it is full the oldest
sample is dropped), drained by a thread of its own that decodes and hands the data to the observer
(which queues it, arcloop.live.observer.Queued, and returns). So this subscriber can never push back
on a publisher: the camera frames are published with congestion control BLOCK for the daemon, and a
slow live view must not stall them (the daemon's stream watch would stop the robot). A message that
does not decode is counted and skipped. On a real cell whose frames do not travel over Zenoh
(a GenICam source read by the daemon) there are no camera frames: the flame observations, the
heights and the scene still flow.
"""
from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass
from typing import Any, Callable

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

    def __init__(self, session: Any, keys: Any, observer: Any, frames: bool = True, ring: int = 16,
                 frame_key: str | None = None) -> None:
        import zenoh

        self.observer = observer
        self.counters = FeedCounters()
        self._subs: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        streams: list[tuple[str, Callable[[Any], None], int]] = []
        if frames:
            # the daemon's previews (camera/preview) or every frame (camera/frame): the same message
            streams.append((frame_key or keys.camera_frame, self._on_frame, ring))
        streams += [(keys.flame_observation, self._on_flame, 4 * ring), (keys.robot_state, self._on_state, ring)]
        for key, handle, size in streams:
            sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(size))
            self._subs.append(sub)
            t = threading.Thread(target=self._drain, args=(sub, handle), name=f"arcloop-feed-{key.rsplit('/', 1)[-1]}",
                                 daemon=True)
            t.start()
            self._threads.append(t)

    def _drain(self, sub: Any, handle: Callable[[Any], None]) -> None:
        import zenoh

        while not self._stop.is_set():
            try:
                sample = sub.handler.recv()
            except zenoh.ZError:   # undeclared: the feed is closing
                return
            except Exception:
                return
            try:
                handle(sample)
            except Exception as e:   # the observer is guarded; this is a decoding surprise: count, go on
                self.counters.malformed += 1
                log.debug("live feed: %s", e)

    def _on_frame(self, sample: Any) -> None:
        try:
            header, pixels = decode_frame(sample.payload.to_bytes())
        except FrameError:
            self.counters.malformed += 1
            return
        self.counters.frames += 1
        self.observer.frame(header, pixels)

    def _json(self, sample: Any, kind: type = dict) -> Any:
        """The sample's JSON if it is a ``kind``, else None (counted as malformed)."""
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            msg = None
        if not isinstance(msg, kind):
            self.counters.malformed += 1
            return None
        return msg

    def _on_flame(self, sample: Any) -> None:
        # the daemon's observations since its last message: a JSON array, oldest first
        batch = self._json(sample, list)
        for msg in batch or []:
            if not isinstance(msg, dict):
                self.counters.malformed += 1
                continue
            self.counters.flames += 1
            self.observer.flame(msg)

    def _on_state(self, sample: Any) -> None:
        msg = self._json(sample)
        if msg is not None:
            self.counters.states += 1
            self.observer.robot_state(msg)

    def close(self) -> None:
        self._stop.set()
        for s in self._subs:
            try:
                s.undeclare()   # ends the drain threads' recv()
            except Exception:   # the session may be closed already
                pass
        for t in self._threads:
            t.join(2.0)
        self._subs.clear()
        self._threads.clear()
