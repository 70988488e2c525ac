"""A minimal Foxglove WebSocket client for the tests (the `websockets` package, no foxglove code).

It speaks the protocol as the Foxglove app does: subprotocol ``foxglove.sdk.v1`` (or the older
``foxglove.websocket.v1``), reads ``serverInfo`` and ``advertise``, subscribes to every channel, and
collects the binary ``messageData`` frames (opcode 1, uint32 subscription id, uint64 log time, payload).
"""
from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from typing import Callable

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


@dataclass
class Collected:
    subprotocol: str | None = None
    server_info: dict | None = None
    channels: dict[int, dict] = field(default_factory=dict)        # channel id -> advertised channel
    messages: dict[str, list[bytes]] = field(default_factory=dict)  # topic -> payloads in arrival order

    def topics(self) -> dict[str, dict]:
        return {c["topic"]: c for c in self.channels.values()}

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, []))


def connect(url: str, timeout_s: float = 20.0):
    """Connects, retrying until the server listens (it starts with the build)."""
    from websockets.sync.client import connect as ws_connect

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return ws_connect(url, subprotocols=SUBPROTOCOLS, open_timeout=2.0, max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def collect(url: str, until: Callable[[Collected], bool], timeout_s: float = 60.0) -> Collected:
    """Subscribes to every advertised channel and collects messages until ``until(collected)`` or timeout."""
    out = Collected()
    subs: dict[int, str] = {}
    next_sub = 1
    with connect(url) as ws:
        out.subprotocol = ws.subprotocol
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not until(out):
            try:
                msg = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:   # the server stopped (the build ended)
                break
            if isinstance(msg, str):
                d = json.loads(msg)
                if d["op"] == "serverInfo":
                    out.server_info = d
                elif d["op"] == "advertise":
                    new = []
                    for c in d["channels"]:
                        out.channels[c["id"]] = c
                        subs[next_sub] = c["topic"]
                        new.append({"id": next_sub, "channelId": c["id"]})
                        next_sub += 1
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif msg[0] == 1:
                sub_id, _log_time = struct.unpack_from("<IQ", msg, 1)
                out.messages.setdefault(subs[sub_id], []).append(bytes(msg[13:]))
    return out
