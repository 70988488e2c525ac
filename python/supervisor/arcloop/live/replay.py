"""Serve a recorded build (``DIR/build.mcap``) on the live port, as the build served it.

Every channel of the recording is advertised with its own schema and encoding; messages are sent in
log-time order, paced at ``speed`` x their recorded rate (0: as fast as possible). Playback starts
when the first client subscribes to a channel (or at once with ``wait_for_client=False``), so an
operator who connects late still sees the build from its first layer.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

log = logging.getLogger("arcloop.live.replay")

#: messages buffered per client by the replay's server (foxglove-sdk's message_backlog_size)
REPLAY_BACKLOG = 4096


class ReplayError(RuntimeError):
    """A recording that cannot be replayed (one line: the file and what is wrong)."""


@dataclass
class ReplayResult:
    messages: int
    channels: int
    duration_s: float


def find_recording(path: str | Path) -> Path:
    """DIR/build.mcap for a build folder, the file itself for an .mcap."""
    p = Path(path)
    if p.is_dir():
        rec = p / "build.mcap"
        if not rec.is_file():
            raise ReplayError(f"{p}: no recording here (no build.mcap; a build that crashed leaves "
                              f".build.mcap.tmp, readable with the mcap tools)")
        return rec
    if p.is_file():
        return p
    raise ReplayError(f"{p}: no such folder or file")


class _FirstSubscribe:
    """A foxglove ServerListener that sets an event when any client subscribes, and counts the topics."""

    def __init__(self) -> None:
        self.subscribed = threading.Event()
        self._topics: set[str] = set()
        self._lock = threading.Lock()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._topics.add(channel.topic)   # a foxglove.websocket.ChannelView
        self.subscribed.set()

    def topics(self) -> int:
        with self._lock:
            return len(self._topics)


class Replay:
    def __init__(self, recording: Path, host: str = "127.0.0.1", port: int = 8765, name: str = "arcloop replay") -> None:
        import foxglove

        self.recording = recording
        self.listener = _FirstSubscribe()
        self._ctx = foxglove.Context()   # kept: a collected context closes its channels
        # A replay sends faster than it was recorded (--speed 0: as fast as it can): the server's per-client
        # backlog (the SDK drops the oldest past it) is sized for bursts of a build's messages (about one
        # IR image in 30 of them: ~20 MB at most), so a client that reads steadily misses none.
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self._ctx,
                                            server_listener=self.listener, message_backlog_size=REPLAY_BACKLOG)
        self.url = f"ws://{host}:{self.server.port}"
        self._channels: dict[int, Any] = {}
        self._stop = threading.Event()

    @property
    def port(self) -> int:
        return int(self.server.port)

    def _advertise(self, summary: Any) -> None:
        import foxglove

        for cid, ch in summary.channels.items():
            sch = summary.schemas.get(ch.schema_id)
            schema = None if sch is None else foxglove.Schema(name=sch.name, encoding=sch.encoding, data=sch.data)
            self._channels[cid] = foxglove.Channel(ch.topic, schema=schema, message_encoding=ch.message_encoding,
                                                   context=self._ctx, metadata=dict(ch.metadata))

    def play(self, speed: float = 1.0, wait_for_client: bool = True, loop: bool = False,
             on_start: Callable[[], None] | None = None) -> ReplayResult:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader

        try:
            f = open(self.recording, "rb")
        except OSError as e:
            raise ReplayError(f"{self.recording}: cannot read: {e.strerror}") from None
        with f:
            try:
                reader = make_reader(f)
                summary = reader.get_summary()
            except (McapError, ValueError, EOFError) as e:
                raise ReplayError(f"{self.recording}: not a readable MCAP file ({e})") from None
            if summary is None or not summary.channels:
                raise ReplayError(f"{self.recording}: no channels in the recording")
            self._advertise(summary)
            if on_start:
                on_start()
            if wait_for_client:
                while not self.listener.subscribed.wait(0.2):
                    if self._stop.is_set():
                        return ReplayResult(0, len(self._channels), 0.0)
                # The client's other subscriptions arrive right after the first: a message logged before its
                # channel is subscribed is lost to that client. Wait for all of them, or 2 s (a client may
                # subscribe to only some, as a Foxglove layout does).
                t_end = time.monotonic() + 2.0
                while self.listener.topics() < len(self._channels) and time.monotonic() < t_end:
                    if self._stop.wait(0.02):
                        return ReplayResult(0, len(self._channels), 0.0)
            n, t_wall0 = 0, time.monotonic()
            while True:
                t_rec0 = None
                for _, channel, message in reader.iter_messages(log_time_order=True):
                    if self._stop.is_set():
                        return ReplayResult(n, len(self._channels), time.monotonic() - t_wall0)
                    if t_rec0 is None:
                        t_rec0, t_play0 = message.log_time, time.monotonic()
                    if speed > 0:
                        due = t_play0 + (message.log_time - t_rec0) * 1e-9 / speed
                        delay = due - time.monotonic()
                        if delay > 0:
                            self._stop.wait(delay)
                    self._channels[channel.id].log(message.data, log_time=time.time_ns())
                    n += 1
                if not loop:
                    break
        return ReplayResult(n, len(self._channels), time.monotonic() - t_wall0)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self._stop.set()
        self.server.stop()
