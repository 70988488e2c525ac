#!/usr/bin/env python3
"""The recording's cost (DIR/build.mcap, foxglove-sdk's MCAP writer): what a 20-layer twin build logs into
it, 15,000 flame observations (JSON, one per camera frame) and one 320x240 mono16 IR frame per 30 of them
(``live.record_frame_every``), through the supervisor's recorder (``FoxglovePublisher``: its flame
annotations and images), with the writer options the supervisor uses
(``arcloop.live.session.recording_writer_options``: zstd level 1 in the logging thread) next to zstd's
default level 3 (in the logging thread, and on the SDK's own compression threads, its default) and, for scale,
lz4 and no compression, in the same run: CPU seconds
of the process, the longest single hook call (it holds the GIL: every other thread of the supervisor waits
that long) and the file size.

    .venv/bin/python bench/recording_bench.py [--observations 15000]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np


def one(opts, n: int, frames: list[np.ndarray]) -> tuple[float, float, float]:
    """(CPU s, longest hook call s, file MB): the supervisor's recorder (FoxglovePublisher on its own
    context, as LiveSession.start opens it) given ``n`` observations and a frame before every 30th."""
    import foxglove

    from arcloop import core
    from arcloop.live.foxglove_sink import FoxglovePublisher

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "build.mcap")
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(path, allow_overwrite=True, context=ctx, writer_options=opts)
        pub = FoxglovePublisher(ctx)
        header = core.FrameHeader()
        obs = {"t": 1.0, "frame": 0, "layer": 5, "status": 2, "u": 160.5, "v": 120.25, "height_mm": 55.123,
               "segment": 20, "quality_mm": 0.5}
        worst, c0 = 0.0, time.process_time()
        for i in range(n):
            if i % 30 == 0:
                header.frame_index = i
                t = time.perf_counter()
                pub.frame(header, frames[(i // 30) % len(frames)])
                worst = max(worst, time.perf_counter() - t)
            obs["frame"] = i
            t = time.perf_counter()
            pub.flame(obs)
            worst = max(worst, time.perf_counter() - t)
        writer.close()
        return time.process_time() - c0, worst, os.path.getsize(path) / 1e6


def main() -> int:
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    from arcloop.live.session import recording_writer_options

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--observations", type=int, default=15000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    # the twin's background: 7500 counts and the sensor's noise (the arc's few hundred pixels change little)
    frames = [(7500 + rng.normal(0, 35, (240, 320))).astype(np.uint16) for _ in range(8)]
    cases = [("the supervisor's (zstd level 1 in the logging thread)", recording_writer_options()),
             ("baseline: zstd's default level 3 in the logging thread", MCAPWriteOptions(compression_threads=0)),
             ("baseline: zstd level 3 on the SDK's threads (its default)", MCAPWriteOptions()),
             ("lz4", MCAPWriteOptions(compression=MCAPCompression.Lz4)),
             ("no compression", MCAPWriteOptions(compression=None))]
    for name, opts in cases:
        cpu, worst, mb = one(opts, args.observations, frames)
        print(f"recording, {args.observations} observations + {args.observations // 30} frames: {name}: "
              f"{cpu:.2f} CPU s, longest call {worst * 1e3:.1f} ms, {mb:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
