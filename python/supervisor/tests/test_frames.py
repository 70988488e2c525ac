"""The camera frame message: Python packing and the C++ codec agree byte for byte."""
from __future__ import annotations

import numpy as np
import pytest

from arcloop import core
from arcloop.frames import FrameFormatError, FrameMeta, pack_frame, unpack_frame


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_python_and_cpp_frame_codecs_agree(dtype):
    rng = np.random.default_rng(1)
    img = rng.integers(0, np.iinfo(dtype).max, size=(240, 320), dtype=dtype)
    meta = FrameMeta(index=123456789012, t_ns=-5, job_line=17, flags=1)
    py_bytes = pack_frame(img, meta)
    cpp_bytes = core.encode_frame_message(img, meta.index, meta.t_ns, meta.job_line, meta.flags)
    assert py_bytes == cpp_bytes
    back, m = core.decode_frame_message(py_bytes)
    np.testing.assert_array_equal(back, img)
    assert m == {"index": meta.index, "t_ns": -5, "job_line": 17, "flags": 1}
    img2, meta2 = unpack_frame(cpp_bytes)
    np.testing.assert_array_equal(img2, img)
    assert meta2 == meta


def test_malformed_frames_are_refused_on_both_sides():
    good = pack_frame(np.zeros((4, 5), np.uint16), FrameMeta(1, 2))
    for bad, why in [(good[:30], "too_short|shorter"), (b"XXXX" + good[4:], "magic"), (good + b"\0", "size|expected"),
                     (good[:6] + b"\x07\x00" + good[8:], "pixel")]:
        with pytest.raises(ValueError, match=why):
            core.decode_frame_message(bad)
        with pytest.raises(FrameFormatError):
            unpack_frame(bad)
    with pytest.raises(FrameFormatError):
        pack_frame(np.zeros((2, 2), np.float32), FrameMeta(0, 0))
