"""The camera-frame message on ``arcloop/<cell>/camera/frame``: a fixed binary header + pixels.

One definition, mirrored byte for byte by ``cpp/include/arcloop/frame_message.h`` (the daemon
decodes it there); ``tests/test_renderer.py`` checks both agree. Little-endian::

    offset size field
         0    4 magic          b"ALFR"
         4    2 version        1
         6    2 header_size    40 (pixels start here)
         8    2 width          pixels per row
        10    2 height         rows
        12    1 dtype          1 = uint16, 2 = uint8
        13    1 flags          bit 0 arc on (commanded), bit 1 arc visible in the frame
        14    2 reserved       0
        16    8 timestamp_ns   int64, exposure time (ns since the epoch of the sender's clock)
        24    8 frame_index    uint64, counts every frame the camera took (gaps = dropped frames)
        32    4 job_line       int32, controller job line running at exposure (-1 unknown)
        36    4 layer          int32, layer being built (-1 unknown)
        40  w*h*bytes pixels   row-major, little-endian
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

MAGIC = b"ALFR"
VERSION = 1
HEADER = struct.Struct("<4sHHHHBBHqQii")
HEADER_SIZE = HEADER.size  # 40
DTYPE_UINT16 = 1
DTYPE_UINT8 = 2
FLAG_ARC_ON = 0x01
FLAG_ARC_VISIBLE = 0x02
_DTYPES = {DTYPE_UINT16: np.dtype("<u2"), DTYPE_UINT8: np.dtype("u1")}
_CODES = {np.dtype("uint16"): DTYPE_UINT16, np.dtype("uint8"): DTYPE_UINT8}

assert HEADER_SIZE == 40


class FrameError(ValueError):
    """A frame message that does not match the layout."""


@dataclass
class FrameHeader:
    width: int
    height: int
    dtype: int
    flags: int
    timestamp_ns: int
    frame_index: int
    job_line: int = -1
    layer: int = -1
    version: int = VERSION

    @property
    def arc_on(self) -> bool:
        return bool(self.flags & FLAG_ARC_ON)

    @property
    def arc_visible(self) -> bool:
        return bool(self.flags & FLAG_ARC_VISIBLE)


def encode_frame(pixels: np.ndarray, timestamp_ns: int, frame_index: int, job_line: int = -1, layer: int = -1,
                 flags: int = 0) -> bytes:
    """Header + pixels of a 2-D uint16 or uint8 image (height, width)."""
    px = np.asarray(pixels)
    if px.ndim != 2 or px.dtype not in _CODES:
        raise FrameError(f"pixels: expected a 2-D uint16 or uint8 array, got {px.dtype} shape {px.shape}")
    h, w = px.shape
    if not (1 <= w <= 65535 and 1 <= h <= 65535):
        raise FrameError(f"pixels: size {w}x{h} out of range")
    code = _CODES[px.dtype]
    head = HEADER.pack(MAGIC, VERSION, HEADER_SIZE, w, h, code, flags & 0xFF, 0, int(timestamp_ns),
                       int(frame_index), int(job_line), int(layer))
    return head + np.ascontiguousarray(px, dtype=_DTYPES[code]).tobytes()


def decode_frame(data: bytes | bytearray | memoryview) -> tuple[FrameHeader, np.ndarray]:
    """(header, pixels) of a frame message; FrameError says what is wrong."""
    buf = memoryview(data).cast("B")
    if buf.nbytes < HEADER_SIZE:
        raise FrameError(f"frame message: {buf.nbytes} bytes, shorter than the {HEADER_SIZE}-byte header")
    magic, version, hsize, w, h, code, flags, _, ts, idx, line, layer = HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise FrameError(f"frame message: bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise FrameError(f"frame message: version {version}, this reader knows {VERSION}")
    if hsize < HEADER_SIZE:
        raise FrameError(f"frame message: header_size {hsize} < {HEADER_SIZE}")
    if code not in _DTYPES:
        raise FrameError(f"frame message: unknown dtype code {code}")
    dt = _DTYPES[code]
    need = hsize + w * h * dt.itemsize
    if buf.nbytes != need:
        raise FrameError(f"frame message: {buf.nbytes} bytes, expected {need} for {w}x{h} {dt.name}")
    px = np.frombuffer(buf, dtype=dt, count=w * h, offset=hsize).reshape(h, w)
    return FrameHeader(w, h, code, flags, ts, idx, line, layer, version), px
