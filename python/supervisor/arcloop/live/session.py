"""Starts and stops a build's live view and recording; turns the plan and the store into observer data.

    live = LiveSession.start(out_dir, cell_config.live, LiveOptions(...))   # server + DIR/build.mcap
    live.observer.build_started(build_info(plan, ...))                     # the build calls the hooks
    feed = live.attach(cell.session, keys)                                 # the cell's Zenoh streams
    ...
    live.close()                                                           # build.mcap is renamed in place

The recording is written to ``DIR/.build.mcap.tmp`` and renamed to ``DIR/build.mcap`` (fsync first)
when the session closes, so ``build.mcap`` is always a whole file; a resumed build records
``build.resume1.mcap``, ``build.resume2.mcap``... beside it. A crashed build leaves the ``.tmp``
(MCAP readers recover what was written up to the crash).
"""
from __future__ import annotations

import logging
import os
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from arcloop.config.cell import LiveConfig
from arcloop.live.cell_feed import CellFeed
from arcloop.live.observer import BuildInfo, Guarded, LayerView, Queued

log = logging.getLogger("arcloop.live")


@dataclass
class LiveOptions:
    """Command-line overrides of the cell config's ``live`` section (None: the config's)."""

    enabled: bool | None = None
    host: str | None = None
    port: int | None = None
    record: bool = True

    def resolve(self, cfg: LiveConfig) -> LiveConfig:
        # the config's section with the overrides given (every other key as it is)
        given = {k: v for k, v in (("enabled", self.enabled), ("host", self.host), ("port", self.port)) if v is not None}
        return replace(cfg, **given)

    def preview_every(self, cfg: LiveConfig) -> int:
        """The daemon's preview decimation this build needs (:meth:`LiveConfig.preview_every_for`)."""
        s = self.resolve(cfg)
        return s.preview_every_for(s.enabled, self.record)


def recording_writer_options() -> Any:
    """The recording's MCAP writer options: zstd level 1 in the logging thread. With the SDK's default
    compression threads the log call that closes a chunk waits for them with the GIL held (38 ms stalls of the
    whole supervisor, against 10 ms) and the same file takes 43 % more CPU; zstd's default level 3 searches
    for matches the IR frames' sensor noise hardly has: ~3x the CPU of level 1 for a file 7 % smaller
    (bench/recording_bench.py)."""
    from foxglove.mcap import MCAPWriteOptions

    return MCAPWriteOptions(compression_threads=0, compression_level=1)


def recording_path(out: Path) -> Path:
    """build.mcap, or the first free build.resumeN.mcap when a run already recorded one (whole, or the
    ``.tmp`` a crashed run left: that is kept, it is the only record of its layers)."""
    p = out / "build.mcap"
    n = 0
    while p.exists() or (out / f".{p.name}.tmp").exists():
        n += 1
        p = out / f"build.resume{n}.mcap"
    return p


def _fsync_rename(tmp: Path, final: Path) -> None:
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, final)
    dfd = os.open(final.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def disk_reserve_bytes(folder: Path) -> int:
    """Free space the recording leaves on ``folder``'s file system for the build store: 256 MiB, or a
    quarter of a small file system."""
    st = os.statvfs(folder)
    return int(min(256 * 2**20, 0.25 * st.f_blocks * st.f_frsize))


def disk_free_bytes(folder: Path) -> int:
    st = os.statvfs(folder)
    return int(st.f_bavail * st.f_frsize)


class SpaceGuard:
    """Stops the recording before it takes the space the build store needs: every ``period_s`` it checks
    the free space of the build folder and, below :func:`disk_reserve_bytes`, calls ``stop`` once. The
    store holds what matters; the recording is extra."""

    def __init__(self, folder: Path, stop: Any, period_s: float = 0.5) -> None:
        import threading

        self.folder, self._stop_recording, self.period_s = folder, stop, period_s
        self.reserve = disk_reserve_bytes(folder)
        self.tripped = False
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live-space-guard", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._done.wait(self.period_s):
            try:
                free = disk_free_bytes(self.folder)
            except OSError:
                continue
            if free < self.reserve:
                self.tripped = True
                log.warning("recording stopped: %s has %.1f MB free, less than the %.1f MB kept for the build "
                            "store", self.folder, free / 1e6, self.reserve / 1e6)
                self._stop_recording()
                return

    def close(self) -> None:
        self._done.set()
        self._thread.join(2.0)


@dataclass
class LiveSession:
    settings: LiveConfig
    observer: Guarded
    queues: dict[str, Queued] = field(default_factory=dict)
    server: Any = None
    url: str | None = None
    recording: Path | None = None
    _writer: Any = None
    _tmp: Path | None = None
    _feeds: list[CellFeed] = field(default_factory=list)
    _publishers: dict[str, Any] = field(default_factory=dict)
    #: the foxglove-sdk contexts: a context that is garbage-collected closes its channels
    _contexts: list[Any] = field(default_factory=list)
    _guard: SpaceGuard | None = None
    #: why the recording stopped before the build ended ("" if it did not)
    recording_stopped: str = ""

    @classmethod
    def start(cls, out: Path, cfg: LiveConfig, opts: LiveOptions | None = None, name: str = "arcloop") -> "LiveSession":
        """The live server (unless disabled) and the recording; a live server that cannot start (port in use)
        is logged and left out: the build goes on, recorded."""
        import foxglove

        from arcloop.live.foxglove_sink import FoxglovePublisher

        opts = opts or LiveOptions()
        s = opts.resolve(cfg)
        sess = cls(settings=s, observer=Guarded([]))
        if opts.record:
            ctx = foxglove.Context()
            sess._contexts.append(ctx)
            sess.recording = recording_path(out)
            sess._tmp = out / f".{sess.recording.name}.tmp"
            sess._writer = foxglove.open_mcap(str(sess._tmp), allow_overwrite=True, context=ctx,
                                              writer_options=recording_writer_options())
            pub = FoxglovePublisher(ctx)
            sess._publishers["record"] = pub
            # deeper than the live queue: a recording should lose nothing a loaded host can catch up on
            sess.queues["record"] = Queued(pub, "record", maxsize=1024, frame_every=s.every(s.record_frame_every))
            sess._guard = SpaceGuard(out, sess._stop_recording)
        if s.enabled:
            ctx = foxglove.Context()
            sess._contexts.append(ctx)
            try:
                sess.server = foxglove.start_server(name=name, host=s.host, port=s.port, context=ctx)
            except Exception as e:  # the view is optional, the build is not
                log.warning("live view not started on %s:%d: %s", s.host, s.port, e)
                print(f"arcloop: live view not started on {s.host}:{s.port}: {e}", file=sys.stderr)
            else:
                sess.url = f"ws://{s.host}:{sess.server.port}"
                pub = FoxglovePublisher(ctx)
                sess._publishers["live"] = pub
                sess.queues["live"] = Queued(pub, "live", maxsize=64, frame_every=s.every(s.frame_every))
                log.info("live view on %s (Foxglove: Open connection -> Foxglove WebSocket)", sess.url)
                print(f"arcloop: live view on {sess.url} (Foxglove app: Open connection, Foxglove WebSocket)",
                      file=sys.stderr)
        sess.observer = Guarded(list(sess.queues.values()))
        return sess

    def _stop_recording(self) -> None:
        """The disk is nearly full: no more messages to the recording; its file is closed as it is."""
        import threading

        q = self.queues.get("record")
        if q is not None:
            q.frame_every = 0   # nothing large from now on
        writer, self._writer = self._writer, None
        self.recording_stopped = "the build folder's disk is nearly full"
        if writer is not None:
            # closing flushes what is buffered; in a thread of its own, so a full disk never blocks the guard
            threading.Thread(target=self._close_writer, args=(writer,), daemon=True).start()

    def _close_writer(self, writer: Any) -> None:
        try:
            writer.close()
            _fsync_rename(self._tmp, self.recording)
        except Exception as e:  # noqa: BLE001 - the partial .tmp stays, readable up to its last chunk
            log.warning("the recording %s could not be closed (%s); its .tmp holds what was written", self._tmp, e)

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.port)

    def attach(self, session: Any, keys: Any) -> CellFeed:
        """Subscribes to the cell's streams (frames only when someone keeps them: the daemon's previews,
        or every camera frame with ``live.preview_every`` 0)."""
        frames = "live" in self.queues or bool(self.settings.record_frame_every)
        key = keys.camera_preview if self.settings.preview_every > 0 else keys.camera_frame
        feed = CellFeed(session, keys, self.observer, frames=frames, frame_key=key)
        self._feeds.append(feed)
        return feed

    def stats(self) -> dict[str, Any]:
        """Calls, drops and errors per sink, frames seen and sent: what the live view cost and lost."""
        out: dict[str, Any] = {"url": self.url, "recording": str(self.recording) if self.recording else None,
                               "observer_errors": self.observer.counters.errors}
        for name, q in self.queues.items():
            pub = self._publishers[name]
            out[name] = {"calls": q.counters.calls, "dropped": q.counters.dropped, "errors": q.errors,
                         "frames_seen": q.frames_seen, "frames_sent": pub.frames_sent}
        if self._feeds:
            c = self._feeds[0].counters
            out["feed"] = {"frames": c.frames, "flames": c.flames, "states": c.states, "malformed": c.malformed}
        return out

    def close(self) -> dict[str, Any]:
        """Stops the feeds, drains the queues, closes the recording (renamed in place) and the server."""
        if self._guard is not None:
            self._guard.close()
        for f in self._feeds:
            f.close()
        for q in self.queues.values():
            q.close()
        stats = self.stats()
        if self.recording_stopped:
            stats["recording_stopped"] = self.recording_stopped
        if self._writer is not None:
            try:
                self._writer.close()
                _fsync_rename(self._tmp, self.recording)
                stats["recording_bytes"] = self.recording.stat().st_size
            except Exception as e:  # the build's results are in the store; the recording is extra
                log.warning("the recording %s was not closed cleanly: %s", self._tmp, e)
            self._writer = None
        if self.server is not None:
            self.server.stop()
            self.server = None
        return stats


# ---- the build's data, in the observer's shapes ---------------------------------------------

def build_info(plan: Any, part: str, mode: str, planned_layers: int, out: Path) -> BuildInfo:
    """Segment deposit points, build directions, torch and camera poses in P from the plan."""
    p_P = np.asarray(plan.p_P, float)                       # [L, N+1, 3]
    X_PT = np.asarray(plan.X_PT, float)                     # [L, N+1, 4, 4]
    mid = 0.5 * (p_P[:, :-1] + p_P[:, 1:])
    normals = -X_PT[:, :-1, :3, 2]                           # z_T points into the part: build direction is -z_T
    X_mid = X_PT[:, :-1].copy()
    X_mid[:, :, :3, 3] = mid
    X_PC = None
    if getattr(plan, "X_WC", None) is not None and getattr(plan, "X_WP", None) is not None:
        X_PC = np.linalg.inv(np.asarray(plan.X_WP, float)) @ np.asarray(plan.X_WC, float)
    dh = np.asarray(plan.dh_nom, float)
    scale = float(max(0.25, 0.5 * np.nanmedian(dh[1:]) if dh.shape[0] > 1 else 1.0))
    return BuildInfo(part=part, mode=mode, planned_layers=planned_layers, n_segments=int(mid.shape[1]), out=str(out),
                     segment_points_P=mid, segment_normals_P=normals, X_PT=X_mid, X_PC=X_PC, error_scale_mm=scale)


def layer_view(store: Any, i: int, rmse_mm: float | None, missing: int) -> LayerView:
    """A completed layer from the store (what was recorded, not what was meant)."""
    pl = store.plan_layer(i)
    rec = store.layer(i)
    hs = store.heights(i)
    n = pl["h_d"].shape[0]
    nan = np.full(n, np.nan)
    return LayerView(layer=i, direction=int(pl["direction"]), h_d=pl["h_d"], h=hs["height_mm"], e=hs["error_mm"],
                     v=rec.v_cmd if rec.v_cmd is not None else nan,
                     dh_target=rec.dh_target if rec.dh_target is not None else nan,
                     count=hs["count"], spread=hs["spread_mm"], rmse_mm=rmse_mm, missing=missing)

