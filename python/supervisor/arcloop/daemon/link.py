"""The supervisor's link to the daemon over Zenoh: liveliness, speed plans, layers, heights.

Every call has a timeout and says plainly what did not answer; the sequencer decides
what to do (it pauses, it never guesses).
"""
from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

from arcloop.bus.keys import Keys
from arcloop.bus.session import get_json

log = logging.getLogger("arcloop.daemon_link")


class DaemonUnavailable(RuntimeError):
    """The daemon is gone (liveliness) or did not answer in time."""


class DaemonLink:
    def __init__(self, session: Any, keys: Keys, timeout_s: float = 10.0) -> None:
        import zenoh

        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s
        self._alive = False
        self._heights: dict[int, dict] = {}
        #: heights publications that were not a JSON object with a layer number (dropped)
        self.bad_messages = 0
        self._cond = threading.Condition()
        self._threads: list[threading.Thread] = []
        self._token_sub = session.liveliness().declare_subscriber(keys.daemon_alive,
                                                                  zenoh.handlers.FifoChannel(256), history=True)
        self._heights_sub = session.declare_subscriber(keys.layer_heights_all, zenoh.handlers.FifoChannel(1024))
        for target in (self._watch_token, self._watch_heights):
            t = threading.Thread(target=target, daemon=True)
            t.start()
            self._threads.append(t)

    # ---- background receivers -----------------------------------------------------
    def _watch_token(self) -> None:
        import zenoh

        handler = self._token_sub.handler
        try:
            while True:
                s = handler.recv()
                with self._cond:
                    self._alive = s.kind == zenoh.SampleKind.PUT
                    self._cond.notify_all()
                log.debug("daemon %s", "alive" if self._alive else "gone")
        except zenoh.ZError:
            pass

    def _watch_heights(self) -> None:
        import zenoh

        handler = self._heights_sub.handler
        try:
            while True:
                s = handler.recv()
                try:
                    msg = json.loads(s.payload.to_bytes())
                    layer = int(msg["layer"])
                except (ValueError, KeyError, TypeError):
                    # Never fatal: counted and said; the sequencer checks what it takes (heights_check).
                    self.bad_messages += 1
                    log.warning("ignoring a malformed heights message on %s (%d so far)", s.key_expr,
                                self.bad_messages)
                    continue
                with self._cond:
                    self._heights[layer] = msg
                    self._cond.notify_all()
        except zenoh.ZError:
            pass

    def close(self) -> None:
        self._token_sub.undeclare()
        self._heights_sub.undeclare()
        for t in self._threads:
            t.join(2)

    # ---- queries ---------------------------------------------------------------------
    def alive(self) -> bool:
        with self._cond:
            return self._alive

    def wait_alive(self, timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self._alive, timeout_s)

    def _query(self, key: str, payload: Any, what: str) -> dict:
        if not self.alive():
            raise DaemonUnavailable(f"{what}: the daemon is not alive ({self.keys.daemon_alive})")
        replies = get_json(self.session, key, payload=payload, timeout_s=self.timeout_s)
        if not replies:
            raise DaemonUnavailable(f"{what}: no answer on {key} within {self.timeout_s} s")
        return replies[0]

    def status(self) -> dict:
        return self._query(self.keys.daemon_status, None, "status")

    def stream_counters(self) -> tuple[int, int]:
        """(joint states, camera frames) the daemon has received so far: the sequencer's stream watch
        (arcloop.loop.job_watch.StreamWatch) sees a lost stream as a total that stops growing. A daemon
        that does not answer within 1 s raises DaemonUnavailable (a stalled daemon is a lost layer too)."""
        if not self.alive():
            raise DaemonUnavailable(f"status: the daemon is not alive ({self.keys.daemon_alive})")
        replies = get_json(self.session, self.keys.daemon_status, timeout_s=1.0)
        if not replies:
            raise DaemonUnavailable(f"status: no answer on {self.keys.daemon_status} within 1 s")
        m = replies[0].get("measurement", {})
        return int(m.get("joint_states", 0)), int(m.get("frames_in", 0))

    def idle_intensity(self) -> tuple[float | None, int]:
        """(the part's IR intensity in counts between layers, frames it was measured on so far): the
        brightest 4x4 block of the latest frame seen while no layer was armed (the interpass rule)."""
        m = self.status().get("measurement", {})
        x = m.get("idle_intensity_counts")
        return (None if x is None else float(x)), int(m.get("idle_intensity_frames", 0))

    def speed_plan(self, request: dict) -> dict:
        """Solves one layer's speed profile in the daemon (see SpeedService)."""
        return self._query(self.keys.speed_plan, request, "speed plan")

    def begin_layer(self, layer: dict) -> dict:
        """Tells the daemon the layer about to run: its job, segment lines and geometry."""
        with self._cond:   # heights of an earlier attempt at this layer (aborted) are not this one's
            self._heights.pop(int(layer.get("layer", -1)), None)
        return self._query(self.keys.daemon_layer, layer, f"layer {layer.get('layer')}")

    def wait_heights(self, layer: int, timeout_s: float) -> bool:
        """Waits up to ``timeout_s`` for the layer's heights to be published; True once they are in (not taken)."""
        with self._cond:
            return self._cond.wait_for(lambda: layer in self._heights, timeout_s)

    def heights(self, layer: int, timeout_s: float) -> dict | None:
        """The layer's heights: as published, else asked for (the daemon keeps recent layers)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            if self._cond.wait_for(lambda: layer in self._heights or not self._alive, timeout_s):
                if layer in self._heights:
                    return self._heights.pop(layer)
        # Missed the publication (or it is late): ask.
        left = max(0.5, deadline - time.monotonic())
        try:
            replies = get_json(self.session, self.keys.layer_heights(layer), timeout_s=min(left, self.timeout_s))
        except RuntimeError as e:
            log.warning("layer %d heights: %s", layer, e)
            return None
        return replies[0] if replies else None
