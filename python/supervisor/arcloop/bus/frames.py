"""The camera-frame message on ``arcloop/<cell>/camera/frame``: a fixed binary header + pixels.

The layout is defined once, in C++ (``cpp/include/arcloop/camera/frame_message.h``, which the
daemon decodes with); this module is its Python face through ``arcloop.core``: the same encoder,
decoder, constants and header type. ``decode_frame`` returns a view of the message's pixels (no
copy), read-only for ``bytes``.
"""
from __future__ import annotations

import numpy as np

from arcloop import core

MAGIC: bytes = core.FRAME_MAGIC
VERSION: int = core.FRAME_VERSION
HEADER_SIZE: int = core.FRAME_HEADER_SIZE
DTYPE_UINT16: int = core.FRAME_DTYPE_UINT16
DTYPE_UINT8: int = core.FRAME_DTYPE_UINT8
FLAG_ARC_ON: int = core.FRAME_FLAG_ARC_ON
FLAG_ARC_VISIBLE: int = core.FRAME_FLAG_ARC_VISIBLE

# width, height, dtype, flags, timestamp_ns, frame_index, job_line, layer, version, header_size;
# arc_on and arc_visible from the flags.
FrameHeader = core.FrameHeader


class FrameError(ValueError):
    """A frame message that does not match the layout, or pixels that cannot be sent."""


def encode_frame(pixels: np.ndarray, timestamp_ns: int, frame_index: int, job_line: int = -1, layer: int = -1,
                 flags: int = 0) -> bytes:
    """Header + pixels of a 2-D uint16 or uint8 image (height, width)."""
    try:
        return core.encode_frame_message(np.asarray(pixels), int(timestamp_ns), int(frame_index), int(job_line),
                                         int(layer), int(flags) & 0xFF)
    except ValueError as e:
        raise FrameError(str(e)) from None


def decode_frame(data: bytes | bytearray | memoryview) -> tuple[FrameHeader, np.ndarray]:
    """(header, pixels) of a frame message; FrameError says what is wrong."""
    try:
        return core.decode_frame_message(data)
    except ValueError as e:
        raise FrameError(str(e)) from None
