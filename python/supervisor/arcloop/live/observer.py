"""What the build tells its observers (the live view, the recording): the hook interface and two wrappers.

:class:`BuildObserver` is the interface; :class:`Queued` hands every call to one worker thread through a
bounded queue (the caller never waits: a full queue drops the call and counts it); :class:`Guarded`
fans calls out to observers, catching and counting every error (logged once per kind), so an observer
can never raise into the build.
"""
from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

import numpy as np

log = logging.getLogger("arcloop.live")


@dataclass
class BuildInfo:
    """The build's geometry and identity, told once when the layers start (part frame P, mm)."""

    part: str
    mode: str
    planned_layers: int
    n_segments: int
    out: str
    #: [L, N, 3] nominal deposit point of each segment (the midpoint of its torch path) in P
    segment_points_P: np.ndarray
    #: [L, N, 3] the layer's build direction at each segment (unit, against the torch axis) in P
    segment_normals_P: np.ndarray
    #: [L, N, 4, 4] the torch pose at each segment's midpoint in P (None: no poses in the plan)
    X_PT: np.ndarray | None = None
    #: [L, 4, 4] the camera pose watching each layer in P (None: no camera poses)
    X_PC: np.ndarray | None = None
    #: height error shown as full colour (mm): the colour scale of the part
    error_scale_mm: float = 1.0


@dataclass
class LayerView:
    """One completed layer, per segment in path order (NaN = missing)."""

    layer: int
    direction: int
    h_d: np.ndarray
    h: np.ndarray
    e: np.ndarray
    v: np.ndarray
    dh_target: np.ndarray
    count: np.ndarray
    spread: np.ndarray
    rmse_mm: float | None
    missing: int


class BuildObserver(Protocol):
    """The hooks of a build. Called from the build thread and from Zenoh's threads; implementations are
    wrapped in :class:`Queued` (so they run on their own thread) and :class:`Guarded` (so they cannot raise)."""

    def build_started(self, info: BuildInfo) -> None: ...
    def frame(self, header: Any, pixels: np.ndarray) -> None: ...       #: a camera frame (arcloop.bus.frames)
    def flame(self, obs: dict[str, Any]) -> None: ...                   #: a daemon flame observation
    def robot_state(self, state: dict[str, Any]) -> None: ...           #: a daemon robot/state sample
    def layer_done(self, view: LayerView) -> None: ...
    def status(self, status: dict[str, Any]) -> None: ...               #: the build/status JSON
    def event(self, kind: str, message: str, layer: int | None) -> None: ...   #: a build store event
    def build_finished(self, outcome: str) -> None: ...


HOOKS = ("build_started", "frame", "flame", "robot_state", "layer_done", "status", "event", "build_finished")
#: hooks that are never dropped when the queue is full (rare and needed to make sense of the rest)
_KEEP = frozenset({"build_started", "layer_done", "event", "build_finished", "status"})


@dataclass
class Counters:
    calls: int = 0
    dropped: int = 0
    errors: int = 0
    errors_by_kind: dict[str, int] = field(default_factory=dict)


class Guarded:
    """Fans every hook out to ``observers``; an observer that raises is counted and logged (once per
    exception type and hook), never propagated."""

    def __init__(self, observers: Sequence[Any]) -> None:
        self.observers = list(observers)
        self.counters = Counters()
        self._lock = threading.Lock()

    def _call(self, hook: str, *args: Any) -> None:
        for ob in self.observers:
            try:
                getattr(ob, hook)(*args)
            except Exception as e:  # the live view must never stop the build
                key = f"{hook}: {type(e).__name__}"
                with self._lock:
                    self.counters.errors += 1
                    first = key not in self.counters.errors_by_kind
                    self.counters.errors_by_kind[key] = self.counters.errors_by_kind.get(key, 0) + 1
                if first:
                    log.warning("live view %s failed (counted, further ones not logged): %s", hook, e)

    def __getattr__(self, hook: str) -> Any:
        if hook not in HOOKS:
            raise AttributeError(hook)
        return lambda *args: self._call(hook, *args)


class Queued:
    """Runs ``target``'s hooks on one worker thread; a call returns at once. Frames, flame observations
    and robot states are dropped (and counted) when ``maxsize`` calls wait; the other hooks are kept
    (they are few) unless the queue is twice as full. Only every ``frame_every``-th frame is queued (the
    decimation happens here, before the queue: a skipped frame costs the caller nothing); 0: no frames."""

    def __init__(self, target: Any, name: str, maxsize: int = 64, frame_every: int = 1) -> None:
        if frame_every < 0:
            raise ValueError(f"frame_every: expected >= 0, got {frame_every}")
        self.target = target
        self.frame_every = frame_every
        self.frames_seen = 0
        self.counters = Counters()
        self._q: queue.Queue = queue.Queue(maxsize=2 * maxsize)
        self._soft = maxsize
        self._guard = Guarded([target])
        self._thread = threading.Thread(target=self._work, name=f"arcloop-live-{name}", daemon=True)
        self._thread.start()

    def _put(self, hook: str, args: tuple) -> None:
        if hook == "frame":
            self.frames_seen += 1
            if not self.frame_every or (self.frames_seen - 1) % self.frame_every:
                return
        self.counters.calls += 1
        if hook not in _KEEP and self._q.qsize() >= self._soft:
            self.counters.dropped += 1
            return
        try:
            self._q.put_nowait((hook, args))
        except queue.Full:
            self.counters.dropped += 1

    def _work(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            self._guard._call(item[0], *item[1])

    def __getattr__(self, hook: str) -> Any:
        if hook not in HOOKS:
            raise AttributeError(hook)
        return lambda *args: self._put(hook, args)

    @property
    def errors(self) -> int:
        return self._guard.counters.errors

    def close(self, timeout_s: float = 10.0) -> None:
        """Runs what is queued, then stops the worker (waits at most ``timeout_s``)."""
        try:
            self._q.put(None, timeout=timeout_s)
        except queue.Full:
            log.warning("live view %s: queue still full at close", self._thread.name)
        self._thread.join(timeout_s)
