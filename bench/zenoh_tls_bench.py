"""What the trusted backbone costs: the daemon's query round trip over mutual TLS with access control
next to the same daemon over plain TCP (the baseline), in the same run.

For each transport: a real arcloopd (router, as in the twin) on a free loopback port, a supervisor
session; figures: session open + first answer (the TLS handshake), ``daemon/status`` and a 48-segment
``speed/plan`` round trip p50/p99 (one query in flight). Usage:

    ARCLOOPD=build/arcloopd python bench/zenoh_tls_bench.py [--n 300]
"""
from __future__ import annotations

import argparse
import json
import statistics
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

_REQ = {"dh_target": [1.6 + 0.004 * k for k in range(48)], "a": -0.37, "b": 1.215, "v_min": 3.0, "v_max": 17.0,
        "beta": 0.11}


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def measure(tls: bool, n: int, folder: Path) -> dict:
    import yaml

    port = free_tcp_port()
    cell = f"bench{port}"
    proto = "tls" if tls else "tcp"
    z: dict = {"mode": "router", "listen": [f"{proto}/127.0.0.1:{port}"], "multicast_scouting": False}
    if tls:
        keys = make_cell_keys(folder / "keys", cell=cell)
        z["tls"] = {"ca_certificate": str(keys.ca), "certificate": str(keys.folder / "{identity}.pem"),
                    "private_key": str(keys.folder / "{identity}.key")}
    else:
        z["allow_plain"] = True
    daemon_yaml = folder / f"daemon_{proto}.yaml"
    daemon_yaml.write_text(yaml.safe_dump({"cell": cell, "zenoh": z,
                                           "controller": {"state_host": "127.0.0.1", "state_port": 0}}))
    client_yaml = folder / f"client_{proto}.yaml"
    client_yaml.write_text(yaml.safe_dump({"cell": cell, "zenoh": {**z, "mode": "peer", "listen": [],
                                                                   "connect": z["listen"]}}))
    cfg = load_cell_config(client_yaml)
    keys_ = Keys(cell)
    first = open_session(cfg, identity="supervisor")
    try:
        with DaemonProcess(daemon_yaml, cell, first):
            t0 = time.perf_counter()
            s = open_session(cfg, identity="supervisor")
            get_json(s, keys_.daemon_status)
            open_ms = (time.perf_counter() - t0) * 1e3
            try:
                for _ in range(20):   # warm up
                    get_json(s, keys_.daemon_status)
                status, plan = [], []
                for _ in range(n):
                    t0 = time.perf_counter()
                    get_json(s, keys_.daemon_status)
                    status.append((time.perf_counter() - t0) * 1e6)
                    t0 = time.perf_counter()
                    get_json(s, keys_.speed_plan, payload=_REQ)
                    plan.append((time.perf_counter() - t0) * 1e6)
            finally:
                s.close()
    finally:
        first.close()
    return {"transport": "mutual TLS + access control" if tls else "plain TCP (baseline)",
            "open_and_first_answer_ms": round(open_ms, 1),
            "status_rtt_us": {"p50": round(statistics.median(status)), "p99": round(_pct(status, 0.99))},
            "speed_plan_rtt_us": {"p50": round(statistics.median(plan)), "p99": round(_pct(plan, 0.99))}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=300, help="queries of each kind per transport")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="arcloop-tls-bench-") as tmp:
        rows = [measure(False, args.n, Path(tmp)), measure(True, args.n, Path(tmp))]
    for r in rows:
        print(json.dumps(r))
    base, tls = rows
    print(f"status p50: {tls['status_rtt_us']['p50']} us over TLS vs {base['status_rtt_us']['p50']} us plain "
          f"(x{tls['status_rtt_us']['p50'] / base['status_rtt_us']['p50']:.2f}); speed/plan p50: "
          f"{tls['speed_plan_rtt_us']['p50']} vs {base['speed_plan_rtt_us']['p50']} us; open + first answer: "
          f"{tls['open_and_first_answer_ms']} vs {base['open_and_first_answer_ms']} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
