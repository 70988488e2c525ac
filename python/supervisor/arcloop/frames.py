"""The camera frame message on ``arcloop/<cell>/camera/frame`` (Python side).

The layout is defined in ``cpp/include/arcloop/frame_message.h`` (40-byte little-endian
header + row-major pixels); this module packs and unpacks the same bytes, and a test checks
both sides agree byte for byte.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

MAGIC = b"ALFR"
VERSION = 1
HEADER = struct.Struct("<4sHHIIQqiI")  # 40 bytes
assert HEADER.size == 40
FLAG_ARC_ON = 0x1


class FrameFormatError(ValueError):
    pass


@dataclass
class FrameMeta:
    index: int
    t_ns: int          # capture time (ns) in the clock of the joint states
    job_line: int = -1  # -1 unknown
    flags: int = 0


def pack_frame(image: np.ndarray, meta: FrameMeta) -> bytes:
    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise FrameFormatError(f"frame: expected a 2-D uint8 or uint16 array, got {image.dtype} {image.shape}")
    ptype = 1 if image.dtype == np.uint8 else 2
    h, w = image.shape
    head = HEADER.pack(MAGIC, VERSION, ptype, w, h, meta.index, meta.t_ns, meta.job_line, meta.flags)
    return head + np.ascontiguousarray(image, dtype=image.dtype.newbyteorder("<")).tobytes()


def unpack_frame(data: bytes) -> tuple[np.ndarray, FrameMeta]:
    if len(data) < HEADER.size:
        raise FrameFormatError(f"frame: {len(data)} bytes is shorter than the {HEADER.size}-byte header")
    magic, version, ptype, w, h, index, t_ns, line, flags = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise FrameFormatError(f"frame: bad magic {magic!r}")
    if version != VERSION:
        raise FrameFormatError(f"frame: version {version}, expected {VERSION}")
    if ptype not in (1, 2):
        raise FrameFormatError(f"frame: pixel type {ptype}, expected 1 (uint8) or 2 (uint16)")
    dtype = np.uint8 if ptype == 1 else np.dtype("<u2")
    if len(data) != HEADER.size + w * h * ptype:
        raise FrameFormatError(f"frame: {len(data)} bytes, expected {HEADER.size + w * h * ptype} for {w}x{h}")
    img = np.frombuffer(data, dtype=dtype, offset=HEADER.size).reshape(h, w)
    return img, FrameMeta(index, t_ns, line, flags)
