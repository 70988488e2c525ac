"""Tries, as a stranger on the same host would, to change a build through a running daemon, and says
for each attack what the daemon did (docs/reliability.md, "Attacks tried").

    ARCLOOPD=build/arcloopd python tools/attack_cell.py            # the cell as shipped: mutual TLS
    ARCLOOPD=build/arcloopd python tools/attack_cell.py --plain    # the old plain-TCP cell (the before)

It starts its own daemon (a router, as in the twin) on a free loopback port with keys made in a
temporary folder, and a supervisor session that watches what reaches it. Attacks:

- stranger_heights: a peer with no certificate publishes layer/7/heights 3 mm short;
- stranger_arm: the same peer arms daemon/layer 999;
- viewer_arm / viewer_heights: a peer with the cell's viewer certificate does the same;
- huge_plan: a speed/plan query of 5,000,000 targets (the daemon's RSS before/after);
- spoofed_state: 500 UDP state packets from 127.0.0.1 while the controller is at 127.0.0.2.

Prints one JSON object per attack: {"attack", "outcome", ...}. Exit 0.
"""
from __future__ import annotations

import argparse
import json
import socket
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python" / "supervisor"))

from arcloop.bus.certs import make_cell_keys  # noqa: E402
from arcloop.bus.keys import Keys  # noqa: E402
from arcloop.bus.session import get_json, open_session  # noqa: E402
from arcloop.config.cell import load_cell_config  # noqa: E402
from arcloop.daemon.process import DaemonProcess  # noqa: E402
from arcloop.util.netutil import free_tcp_port  # noqa: E402

_LAYER = {"layer": 999, "job": "EVIL", "segment_lines": [["EVIL", 3 + k] for k in range(48)],
          "axis_point_mm": [224.189, 0, 0], "axis_dir": [0, 1, 0], "layer_angle_rad": 0.00746,
          "base_thickness_mm": 4.0, "X_SP": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _peer(endpoint: str, tls: dict | None):
    """A raw Zenoh client (not through arcloop's config): what a stranger would open."""
    import zenoh

    conf: dict = {"mode": "client", "connect": {"endpoints": [endpoint]}, "scouting": {"multicast": {"enabled": False}}}
    if tls:
        conf["transport"] = {"link": {"tls": tls}}
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
    except zenoh.ZError as e:
        return str(e)


def main() -> int:
    import yaml

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plain", action="store_true", help="a plain-TCP cell (no TLS, no access control)")
    ap.add_argument("--no-huge-plan", action="store_true", help="skip the 5-million-target plan (an old daemon "
                    "grows to 1.7 GB on it)")
    args = ap.parse_args()
    out: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="arcloop-attack-") as tmp:
        folder = Path(tmp)
        port = free_tcp_port()
        cell = f"attack{port}"
        proto = "tcp" if args.plain else "tls"
        endpoint = f"{proto}/127.0.0.1:{port}"
        z: dict = {"mode": "router", "listen": [endpoint], "multicast_scouting": False}
        keys = make_cell_keys(folder / "keys", cell=cell)
        if args.plain:
            z["allow_plain"] = True
        else:
            z["tls"] = {"ca_certificate": str(keys.ca), "certificate": str(keys.folder / "{identity}.pem"),
                        "private_key": str(keys.folder / "{identity}.key")}
        (folder / "daemon.yaml").write_text(yaml.safe_dump({"cell": cell, "zenoh": z, "controller": {
            "host": "127.0.0.2", "state_host": "127.0.0.1", "state_port": 0}}))
        (folder / "client.yaml").write_text(yaml.safe_dump({"cell": cell, "zenoh": {
            **z, "mode": "peer", "listen": [], "connect": [endpoint]}}))
        k = Keys(cell)
        sup = open_session(load_cell_config(folder / "client.yaml"), identity="supervisor")
        heard: list[dict] = []
        sub = sup.declare_subscriber(k.layer_heights_all, lambda s: heard.append(json.loads(s.payload.to_bytes())))
        try:
            with DaemonProcess(folder / "daemon.yaml", cell, sup) as d:
                pid = d.proc.pid if hasattr(d, "proc") else None
                ca = str(keys.ca)
                peers = {
                    "stranger": _peer(endpoint, None if args.plain else {"root_ca_certificate": ca}),
                    "viewer": _peer(endpoint, None if args.plain else {
                        "root_ca_certificate": ca, "enable_mtls": True,
                        "connect_certificate": str(keys.certificate("viewer")),
                        "connect_private_key": str(keys.private_key("viewer"))}),
                }
                time.sleep(0.5)
                for who, peer in peers.items():
                    if isinstance(peer, str):
                        out.append({"attack": f"{who}_connect", "outcome": "refused: no session", "error": peer[:200]})
                        continue
                    n0 = len(heard)
                    peer.put(k.layer_heights(7), json.dumps({"layer": 7, "job": "P_L007", "height_mm": [10.0] * 48}))
                    time.sleep(0.5)
                    out.append({"attack": f"{who}_heights", "outcome": "delivered to the supervisor" if len(heard) > n0
                                else "not delivered"})
                    before = get_json(sup, k.daemon_status)[0].get("layer_queries")
                    try:
                        replies = get_json(peer, k.daemon_layer, payload=_LAYER, timeout_s=2.0)
                        res = f"answered {replies}" if replies else "no answer"
                    except RuntimeError as e:
                        res = f"error reply: {e}"
                    after = get_json(sup, k.daemon_status)[0].get("layer_queries")
                    out.append({"attack": f"{who}_arm", "outcome": res, "layer_queries_before": before,
                                "layer_queries_after": after})
                    peer.close()
                # a 5-million-target plan, as the supervisor (the one allowed to ask)
                if not args.no_huge_plan:
                    proc_pid = pid or int(get_json(sup, k.daemon_status)[0]["pid"])
                    rss0 = _rss_mb(proc_pid)
                    t0 = time.monotonic()
                    try:
                        get_json(sup, k.speed_plan, payload={"dh_target": [1.6] * 5_000_000, "a": -0.37, "b": 1.215,
                                                             "v_min": 3.0, "v_max": 17.0, "beta": 0.11}, timeout_s=120)
                        res = "solved"
                    except RuntimeError as e:
                        res = f"refused: {str(e)[:160]}"
                    out.append({"attack": "huge_plan", "outcome": res, "rss_mb_before": round(rss0),
                                "rss_mb_after": round(_rss_mb(proc_pid)), "wall_s": round(time.monotonic() - t0, 2)})
                st_port = get_json(sup, k.daemon_status)[0]["state_port"]
                from arcloop import core

                s = core.Dx200State()
                s.flags = 0x08 | 0x800
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
                    for i in range(500):
                        s.clock = 1000 + i
                        udp.sendto(core.encode_dx200_state(s), ("127.0.0.1", st_port))
                        if i % 25 == 24:
                            time.sleep(0.005)
                time.sleep(0.5)
                st = get_json(sup, k.daemon_status)[0]
                out.append({"attack": "spoofed_state", "outcome": f"{st['state_packets']} taken as joint states",
                            "state_foreign_packets": st.get("state_foreign_packets")})
        finally:
            sub.undeclare()
            sup.close()
    for row in out:
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
