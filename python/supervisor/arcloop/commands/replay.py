"""``arcloop replay DIR [--live-port P]``: serve a recorded build (DIR/build.mcap) to the Foxglove app.

Playback starts when the first client subscribes; after the last message the server stays up (the
app keeps its view) until Ctrl-C, or exits with ``--exit-at-end``.
"""
from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="the build folder (holds build.mcap) or an .mcap file")
    p.add_argument("--live-port", type=int, default=None, metavar="PORT",
                   help="port to serve on (default: the cell config's live.port; 0: a free port, printed)")
    p.add_argument("--live-host", default=None, metavar="HOST", help="address to bind (default: live.host)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (x recorded rate; 0: as fast as possible)")
    p.add_argument("--no-wait", action="store_true", help="start playing at once, not at the first subscription")
    p.add_argument("--loop", action="store_true", help="play the recording again and again")
    p.add_argument("--exit-at-end", action="store_true", help="stop the server after the last message")


def run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from arcloop.config.cell import load_cell_config
    from arcloop.live.replay import Replay, ReplayError, find_recording

    if args.speed < 0:
        print(f"arcloop replay: error: --speed: expected >= 0, got {args.speed}", file=sys.stderr)
        return 2
    if args.live_port is not None and not 0 <= args.live_port <= 65535:
        print(f"arcloop replay: error: --live-port: expected 0..65535, got {args.live_port}", file=sys.stderr)
        return 2
    try:
        rec = find_recording(args.dir)
    except ReplayError as e:
        print(f"arcloop replay: error: {e}", file=sys.stderr)
        return 2
    live = load_cell_config(args.config).live
    host = args.live_host or live.host
    port = live.port if args.live_port is None else args.live_port
    try:
        replay = Replay(rec, host=host, port=port)
    except Exception as e:   # the port is taken, the host is not ours
        print(f"arcloop replay: error: cannot serve on {host}:{port}: {e}", file=sys.stderr)
        return 1
    done = threading.Event()
    old = signal.signal(signal.SIGTERM, lambda *_: (replay.stop(), done.set()))
    try:
        def started() -> None:
            print(json.dumps({"url": replay.url, "port": replay.port, "recording": str(rec)}), flush=True)
            print(f"arcloop replay: serving {rec} on {replay.url}"
                  f"{'' if args.no_wait else ' (playback starts when a client subscribes)'}", file=sys.stderr)
        try:
            res = replay.play(speed=args.speed, wait_for_client=not args.no_wait, loop=args.loop, on_start=started)
        except ReplayError as e:
            print(f"arcloop replay: error: {e}", file=sys.stderr)
            return 2
        print(f"arcloop replay: {res.messages} messages on {res.channels} channels in {res.duration_s:.1f} s",
              file=sys.stderr)
        if not args.exit_at_end:
            while not done.wait(0.5):
                pass
        else:
            # the server sends from its own queues: stopping it at once would drop what a client has not got yet
            done.wait(1.0)
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        signal.signal(signal.SIGTERM, old)
        replay.close()
