"""Test support, run by Debian's python3 (the Aravis GObject bindings, gir1.2-aravis-0.8 + python3-gi):
a GigE Vision client that opens the camera at 127.0.0.1 by address (arv_gv_device_new: no discovery
broadcast), reads N frames and prints, as JSON, per frame: timestamp (ns), GigE Vision frame id, buffer
status and the CRC-32 of its pixels. Not for production code.

usage: python3 _gv_reader.py N PACKET_SIZE     (N = 0: until no frame came for 1.5 s, after a first one
                                              within 20 s)
"""
import json
import sys
import zlib

import gi

gi.require_version("Aravis", "0.8")
from gi.repository import Aravis, Gio  # noqa: E402


def main() -> int:
    n, packet_size = int(sys.argv[1]), int(sys.argv[2])
    lo = Gio.InetAddress.new_from_string("127.0.0.1")
    camera = Aravis.Camera.new_with_device(Aravis.GvDevice.new(lo, lo))
    camera.set_pixel_format(Aravis.PIXEL_FORMAT_MONO_16)
    camera.set_frame_rate(30.0)
    if packet_size:
        camera.gv_set_packet_size(packet_size)
    stream = camera.create_stream(None, None)
    payload = camera.get_payload()
    for _ in range(128):
        stream.push_buffer(Aravis.Buffer.new_allocate(payload))
    camera.start_acquisition()
    print(json.dumps({"ready": True, "device_id": camera.get_device_id()}), flush=True)
    frames = []
    while n == 0 or len(frames) < n:
        b = stream.timeout_pop_buffer(3_000_000 if n else (1_500_000 if frames else 20_000_000))
        if b is None:
            break
        frames.append([b.get_timestamp(), b.get_frame_id(), int(b.get_status()), zlib.crc32(b.get_data())])
        stream.push_buffer(b)
    extra = stream.timeout_pop_buffer(300_000) if n else None   # nothing beyond what was fed
    camera.stop_acquisition()
    print(json.dumps({"frames": frames, "extra": extra is not None}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
