"""A Zenoh echo peer: republishes every sample of ``--in`` on ``--out``, unchanged.

Used by the bus tests and the round-trip benchmark as the Python end of
C++ -> Python -> C++. Prints ``ready`` on stdout once declared; exits on SIGTERM,
on stdin closing, or after ``--count`` echoes.

    python -m arcloop.bus.echo --connect tcp/127.0.0.1:7447 --in a/ping --out a/pong
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="arcloop.bus.echo", description=__doc__.splitlines()[0])
    p.add_argument("--connect", action="append", default=[], help="endpoint to connect to (repeatable)")
    p.add_argument("--listen", action="append", default=[], help="endpoint to listen on (repeatable)")
    p.add_argument("--in", dest="key_in", required=True)
    p.add_argument("--out", dest="key_out", required=True)
    p.add_argument("--count", type=int, default=0, help="exit after this many echoes (0: never)")
    args = p.parse_args(argv)

    import zenoh

    from arcloop.bus.session import zenoh_config
    from arcloop.config.cell import ZenohConfig

    session = zenoh.open(zenoh_config(ZenohConfig(mode="peer", listen=args.listen, connect=args.connect)))
    pub = session.declare_publisher(args.key_out, congestion_control=zenoh.CongestionControl.BLOCK)
    sub = session.declare_subscriber(args.key_in, zenoh.handlers.FifoChannel(65536))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    def watch_stdin() -> None:
        sys.stdin.read()
        stop.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    done = threading.Event()

    def echo() -> None:
        # Blocking recv releases the GIL; it raises once the subscriber is undeclared.
        echoed = 0
        handler = sub.handler
        try:
            while True:
                pub.put(handler.recv().payload)
                echoed += 1
                if args.count and echoed >= args.count:
                    break
        except zenoh.ZError:
            pass
        done.set()

    worker = threading.Thread(target=echo, daemon=True)
    worker.start()
    print("ready", flush=True)
    try:
        while not stop.wait(0.1) and not done.is_set():
            pass
    finally:
        sub.undeclare()
        worker.join(2)
        pub.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
