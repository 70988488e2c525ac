"""A DX200 HSES robot-control responder for the C++ poller tests (hses_state_poller_test.cpp).

Built on yrcom's server codec (yrcom.hses_server_codec: decode_request, encode_response, encode_error),
an implementation independent of arcloop's. Serves, on 127.0.0.1 and a free UDP port:
  0x75 position, instances 1 (RB1), 2 (RB2), 21 (ST1): a pulse record (13 int32)
  0x72 status: data 1, data 2
  0x73 executing job: name, line, step, speed override
anything else: status 0x1f, added status 0xA000 (undefined command); unknown instance: 0x1f / 0xA001.

Prints {"port": P} once it is bound, then reads one JSON object per line on stdin and answers each
with one JSON line on stdout:
  {"mode": "normal" | "stall" | "error" | "garbage" | "late" | "clock"}
      stall: no answers; error: RB2 refused (0x1f / 0xA001); garbage: RB1 answered with 10 bytes;
      late: every answer sent `delay_s` late; clock: RB1 axis 1 = time.monotonic() in us & 0x7fffffff
  {"layout": "yrcom" | "manual"}   answer sub-header: yrcom's command echo, or the manual's
      (service + 0x80, status, added-status size, added status at 28)
  {"positions": {"1": [...], "2": [...], "21": [...]}, "status": [d1, d2], "job": [name, line, step]}
  {"delay_s": s}
  {"stats": true}  -> {"requests": {"0x75": n, ...}, "answered": n}
It exits when stdin closes.
"""
from __future__ import annotations

import json
import socket
import struct
import sys
import threading
import time

from yrcom.hses_server_codec import MalformedRequest, decode_request, encode_error, encode_response

lock = threading.Lock()
cfg = {
    "mode": "normal",
    "layout": "yrcom",
    "delay_s": 0.05,
    "positions": {1: [1000, -2000, 3000, -4000, 5000, -6000], 2: [11, 22, 33, 44, 55, 66], 21: [70000, -80000]},
    "status": [0x08 | 0x04 | 0x40 | 0x80, 0x40],  # running, auto, play, command remote / servo on
    "job": ["LAYER_001", 42, 7],
}
counts: dict[str, int] = {}
answered = 0


def manual(pkt: bytes, service: int) -> bytes:
    """yrcom's answer rewritten in the manual's sub-header layout."""
    b = bytearray(pkt)
    status, added_size, added = b[26], b[28], struct.unpack_from("<H", b, 30)[0]
    b[24], b[25], b[26], b[27] = service | 0x80, status, added_size, 0
    struct.pack_into("<HH", b, 28, added, 0)
    struct.pack_into("<I", b, 12, 0x80000000)
    return bytes(b)


def answer(raw: bytes) -> bytes | None:
    try:
        req = decode_request(raw)
    except MalformedRequest:
        return None
    with lock:
        mode = cfg["mode"]
        key = f"0x{req.cmd:02x}"
        counts[key] = counts.get(key, 0) + 1
        positions = {k: list(v) for k, v in cfg["positions"].items()}
        status = list(cfg["status"])
        job = list(cfg["job"])
        layout = cfg["layout"]
    if mode == "stall":
        return None
    if req.cmd == 0x75:
        if mode == "error" and req.instance == 2:
            out = encode_error(req.cmd, req.req_id, 0x1F, 0xA001)
        elif mode == "garbage" and req.instance == 1:
            return b"YERC\x20\x00garb"
        elif req.instance in positions:
            axes = (positions[req.instance] + [0] * 8)[:8]
            if mode == "clock" and req.instance == 1:
                axes[0] = int(time.monotonic() * 1e6) & 0x7FFFFFFF
            out = encode_response(req.cmd, req.req_id, struct.pack("<13i", 0, 0, 0, 0, 0, *axes))
        else:
            out = encode_error(req.cmd, req.req_id, 0x1F, 0xA001)
    elif req.cmd == 0x72:
        out = encode_response(req.cmd, req.req_id, struct.pack("<2I", *status))
    elif req.cmd == 0x73:
        out = encode_response(req.cmd, req.req_id,
                              job[0].encode("ascii").ljust(32, b"\0") + struct.pack("<3I", job[1], job[2], 10000))
    else:
        out = encode_error(req.cmd, req.req_id, 0x1F, 0xA000)
    return manual(out, req.service) if layout == "manual" else out


def serve(sock: socket.socket, stop: threading.Event) -> None:
    global answered
    sock.settimeout(0.05)
    while not stop.is_set():
        try:
            raw, addr = sock.recvfrom(2048)
        except socket.timeout:
            continue
        except OSError:
            return
        out = answer(raw)
        if out is None:
            continue
        with lock:
            late = cfg["mode"] == "late"
            delay = cfg["delay_s"]
            answered += 1
        if late:
            threading.Timer(delay, lambda o=out, a=addr: _send(sock, o, a)).start()
        else:
            _send(sock, out, addr)


def _send(sock: socket.socket, out: bytes, addr) -> None:
    try:
        sock.sendto(out, addr)
    except OSError:
        pass


def main() -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    stop = threading.Event()
    server = threading.Thread(target=serve, args=(sock, stop), daemon=True)
    server.start()
    print(json.dumps({"port": sock.getsockname()[1]}), flush=True)
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        msg = json.loads(line)
        with lock:
            for k in ("mode", "layout", "delay_s", "status", "job"):
                if k in msg:
                    cfg[k] = msg[k]
            if "positions" in msg:
                cfg["positions"] = {int(k): v for k, v in msg["positions"].items()}
            reply = {"requests": dict(counts), "answered": answered} if msg.get("stats") else {"ok": True}
        print(json.dumps(reply), flush=True)
    stop.set()
    server.join(1.0)
    sock.close()


if __name__ == "__main__":
    main()
