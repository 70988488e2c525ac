"""The camera frame message through the core's codec (arcloop.bus.frames -> arcloop.core), next to the
baseline the Python side used before the layout had one owner: struct + numpy, the 40-byte header
written out by hand. 320x240 uint16 (the A320) and 640x512; medians of 7 runs; both encoders must give
the same bytes (checked first)."""
from __future__ import annotations

import statistics
import struct
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python" / "supervisor"))

from arcloop.bus import frames  # noqa: E402

_HEADER = struct.Struct("<4sHHHHBBHqQii")   # the baseline's own copy of the layout (docs/protocol.md)


def struct_encode(px: np.ndarray, t_ns: int, index: int, line: int, layer: int, flags: int) -> bytes:
    h, w = px.shape
    # as arcloop/frames.py did before issue 11
    head = _HEADER.pack(b"ALFR", 1, 40, w, h, 1, flags & 0xFF, 0, t_ns, index, line, layer)
    return head + np.ascontiguousarray(px, dtype=np.dtype("<u2")).tobytes()


def struct_decode(msg: bytes) -> tuple[tuple, np.ndarray]:
    head = _HEADER.unpack_from(msg, 0)
    w, h = head[3], head[4]
    return head, np.frombuffer(msg, dtype="<u2", count=w * h, offset=40).reshape(h, w)


def median_us(fn, n: int = 2000, repeats: int = 7) -> float:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t) / n)
    return statistics.median(out) * 1e6


def main() -> None:
    rng = np.random.default_rng(0)
    print(f"{'size':>8s} | {'step':6s} | {'core (us)':>10s} | {'struct+numpy (us)':>18s} | core / baseline")
    for h, w in ((240, 320), (512, 640)):
        px = rng.integers(0, 65535, (h, w), dtype=np.uint16)
        args = (px, 1_700_000_000_000_000_000, 42, 7, 3, frames.FLAG_ARC_ON)
        msg = frames.encode_frame(*args)
        assert msg == struct_encode(*args), "the two encoders disagree"
        assert np.array_equal(frames.decode_frame(msg)[1], struct_decode(msg)[1])
        for step, ours, base in (("encode", lambda: frames.encode_frame(*args), lambda: struct_encode(*args)),
                                 ("decode", lambda: frames.decode_frame(msg), lambda: struct_decode(msg))):
            a, b = median_us(ours), median_us(base)
            print(f"{w:>4d}x{h:<3d} | {step:6s} | {a:10.2f} | {b:18.2f} | {a / b:.2f}x")


if __name__ == "__main__":
    main()
