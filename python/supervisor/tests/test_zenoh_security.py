"""The trusted backbone (docs/reliability.md): the cell's keys, mutual TLS and the access control,
against a real daemon (arcloopd) on 127.0.0.1 with real Zenoh sessions.

The daemon here is a router, as in the twin: every other session's messages pass through it, so a
message it refuses reaches nobody.
"""
from __future__ import annotations

import dataclasses
import json
import os
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from arcloop.bus.certs import IDENTITIES, make_cell_keys
from arcloop.bus.keys import Keys
from arcloop.bus.session import get_json, open_session
from arcloop.config.cell import ZenohConfig, load_cell_config
from arcloop.config.schema import ConfigError
from arcloop.daemon.process import DaemonProcess
from arcloop.util.netutil import free_tcp_port

#: A layer spec the daemon arms (the shape of arcloop.daemon.link's daemon/layer query).
_LAYER = {"layer": 7, "job": "L007", "segment_lines": [["L007", 3 + k] for k in range(4)],
          "axis_point_mm": [224.189, 0.0, 0.0], "axis_dir": [0.0, 1.0, 0.0], "layer_angle_rad": 0.00746,
          "base_thickness_mm": 4.0, "X_SP": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}


def test_cell_keys_are_private_and_signed_by_the_cell_ca(tmp_path):
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    keys = make_cell_keys(tmp_path / "k", cell="lab1", sans=("127.0.0.1", "cellpc"))
    ca = x509.load_pem_x509_certificate(keys.ca.read_bytes())
    files = sorted(p.name for p in keys.folder.iterdir())
    assert files == sorted(["ca.pem", "ca.key"] + [f"{i}.{e}" for i in IDENTITIES for e in ("pem", "key")])
    for p in keys.folder.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
    assert stat.S_IMODE(keys.folder.stat().st_mode) == 0o700
    for ident in IDENTITIES:
        cert = x509.load_pem_x509_certificate(keys.certificate(ident).read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == ident
        cert.verify_directly_issued_by(ca)   # raises unless the CA signed it
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
        assert san.get_values_for_type(x509.DNSName) == ["cellpc"]
    other = make_cell_keys(tmp_path / "other")
    stranger = x509.load_pem_x509_certificate(other.certificate("supervisor").read_bytes())
    with pytest.raises(Exception):
        stranger.verify_directly_issued_by(ca)
    assert isinstance(ca.public_key(), ec.EllipticCurvePublicKey)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arcloop", *args], capture_output=True, text=True, timeout=60)


def test_cell_keys_cli_writes_the_files_and_refuses_a_file_as_out(tmp_path):
    r = _cli("cell", "keys", "--out", str(tmp_path / "keys"), "--host", "192.168.255.10")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert Path(out["identities"]["daemon"]["certificate"]).is_file()
    afile = tmp_path / "afile"
    afile.write_text("x")
    r = _cli("cell", "keys", "--out", str(afile))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"arcloop cell keys: {afile}: --out is a file, expected a folder"]


def test_config_asks_for_tls_endpoints_and_their_keys(tmp_path):
    p = tmp_path / "cell.yaml"
    p.write_text("zenoh:\n  listen: [tcp/127.0.0.1:7447]\n")
    with pytest.raises(ConfigError, match=r"zenoh\.listen\[0\]: expected a tls/HOST:PORT endpoint"):
        load_cell_config(p)
    p.write_text("zenoh:\n  listen: [tcp/127.0.0.1:7447]\n  allow_plain: true\n")
    assert load_cell_config(p).zenoh.listen == ["tcp/127.0.0.1:7447"]
    p.write_text("zenoh:\n  listen: [tls/127.0.0.1:7447]\n")
    with pytest.raises(ConfigError, match=r"zenoh\.tls\.ca_certificate: required with tls/ endpoints"):
        load_cell_config(p)
    p.write_text("zenoh:\n  listen: [tls/127.0.0.1:7447]\n  tls: {ca_certificate: k/ca.pem, "
                 "certificate: 'k/{identity}.pem', private_key: 'k/{identity}.key'}\n")
    cfg = load_cell_config(p)
    assert cfg.zenoh.tls.certificate == str(tmp_path / "k" / "{identity}.pem")   # relative to the YAML
    with pytest.raises(ConfigError, match=r"zenoh\.tls\.ca_certificate: cannot read .*k/ca\.pem"):
        open_session(cfg)


@pytest.fixture
def secure_cell(tmp_path: Path):
    """A running daemon (router, mutual TLS, access control) on a free port, and a supervisor session."""
    port = free_tcp_port()
    cell = f"sec{port}"
    keys = make_cell_keys(tmp_path / "keys", cell=cell)
    tls = {"ca_certificate": str(keys.ca), "certificate": str(keys.folder / "{identity}.pem"),
           "private_key": str(keys.folder / "{identity}.key")}
    endpoint = f"tls/127.0.0.1:{port}"
    daemon_yaml = tmp_path / "daemon_cell.yaml"
    daemon_yaml.write_text(yaml.safe_dump({
        "cell": cell, "zenoh": {"mode": "router", "listen": [endpoint], "multicast_scouting": False, "tls": tls},
        "controller": {"state_host": "127.0.0.1", "state_port": 0}}))
    client = ZenohConfig(mode="peer", connect=[endpoint], tls=load_cell_config(daemon_yaml).zenoh.tls)
    sup = open_session(client, identity="supervisor", cell=cell)
    try:
        with DaemonProcess(daemon_yaml, cell, sup) as d:
            yield {"cell": cell, "keys": keys, "endpoint": endpoint, "client": client, "supervisor": sup,
                   "daemon": d}
    finally:
        sup.close()


def _status(session, keys: Keys) -> dict:
    return get_json(session, keys.daemon_status, timeout_s=3.0)[0]


def _raw_session(endpoint: str, tls: dict | None):
    import zenoh

    conf = {"mode": "client", "connect": {"endpoints": [endpoint]}, "scouting": {"multicast": {"enabled": False}}}
    if tls is not None:
        conf["transport"] = {"link": {"tls": tls}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def test_a_peer_without_a_certificate_of_the_cell_ca_cannot_connect(secure_cell, tmp_path):
    import zenoh

    keys = Keys(secure_cell["cell"])
    assert _status(secure_cell["supervisor"], keys)["cell"] == secure_cell["cell"]   # the cell answers us
    ep = secure_cell["endpoint"]
    other = make_cell_keys(tmp_path / "stranger")
    ca = str(secure_cell["keys"].ca)
    attempts = {
        # TLS, trusting the cell's CA, but showing no certificate of its own
        "no certificate": {"root_ca_certificate": ca},
        # a certificate of another CA (named "supervisor"), trusting the cell's CA
        "another CA": {"root_ca_certificate": ca, "enable_mtls": True,
                       "connect_certificate": str(other.certificate("supervisor")),
                       "connect_private_key": str(other.private_key("supervisor"))},
    }
    for why, tls in attempts.items():
        with pytest.raises(zenoh.ZError):   # a client session cannot open without its router
            _raw_session(ep, tls).close()
    # plain TCP to the TLS port: no Zenoh session either
    with pytest.raises(zenoh.ZError):
        _raw_session(ep.replace("tls/", "tcp/"), None).close()
    assert _status(secure_cell["supervisor"], keys)["layer_queries"] == 0


def test_a_viewer_reads_but_cannot_publish_heights_arm_a_layer_or_ask_for_a_plan(secure_cell):
    import zenoh

    keys = Keys(secure_cell["cell"])
    sup = secure_cell["supervisor"]
    # A viewer connects as a client: it reaches the others through the daemon, the router
    viewer = open_session(dataclasses.replace(secure_cell["client"], mode="client"), identity="viewer",
                          cell=secure_cell["cell"])
    try:
        got_sup: list[bytes] = []
        got_viewer: list[str] = []
        lock = threading.Lock()
        s1 = sup.declare_subscriber(keys.layer_heights_all, lambda s: (lock.acquire(), got_sup.append(
            s.payload.to_bytes()), lock.release()))
        s2 = viewer.declare_subscriber(keys.build_status, lambda s: got_viewer.append(s.payload.to_bytes().decode()))
        time.sleep(0.5)   # the declarations reach the router
        # what a viewer may do: read the daemon's status, and receive what the supervisor publishes
        assert _status(viewer, keys)["cell"] == secure_cell["cell"]
        sup.put(keys.build_status, json.dumps({"layer": 1}))
        # what it may not: publish heights, arm a layer, ask for a plan (the daemon never sees them)
        viewer.put(keys.layer_heights(7), json.dumps({"layer": 7, "heights_mm": [1.0, 2.0]}))
        # (only the daemon publishes heights: a viewer's, as a twin's, would be refused alike)
        assert get_json(viewer, keys.daemon_layer, payload=_LAYER, timeout_s=1.0) == []
        req = {"dh_target": [1.6] * 8, "a": -0.37, "b": 1.215, "v_min": 3.0, "v_max": 17.0, "beta": 0.11}
        assert get_json(viewer, keys.speed_plan, payload=req, timeout_s=1.0) == []
        deadline = time.monotonic() + 3.0
        while not got_viewer and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.3)
        assert got_viewer == ['{"layer": 1}']   # the path through the router works ...
        assert got_sup == []                      # ... and the viewer's heights did not pass
        st = _status(sup, keys)
        assert st["layer_queries"] == 0 and st["speed_queries"] == 0 and st["speed_plans"] == 0
        # the supervisor may: the same queries are answered
        assert get_json(sup, keys.daemon_layer, payload=_LAYER)[0] == {"armed": 7, "segments": 4}
        assert get_json(sup, keys.speed_plan, payload=req)[0]["status"] == "solved"
        st = _status(sup, keys)
        assert st["layer_queries"] == 1 and st["speed_queries"] == 1 and st["speed_plans"] == 1
        s1.undeclare()
        s2.undeclare()
    finally:
        viewer.close()


def test_twin_frames_of_another_size_or_replayed_are_counted_never_measured(secure_cell):
    """Only the twin may publish frames (the access control); of its frames the daemon measures only
    those of the camera's size whose index grows and whose time does not run back."""
    import numpy as np

    from arcloop import core

    keys = Keys(secure_cell["cell"])
    twin = open_session(dataclasses.replace(secure_cell["client"], mode="client"), identity="twin",
                        cell=secure_cell["cell"])
    try:
        pub = twin.declare_publisher(keys.camera_frame)
        time.sleep(0.5)
        frame = np.zeros((240, 320), np.uint16)
        sent = [(frame, 1_000_000, 5), (frame, 2_000_000, 6),      # measured
                (frame, 2_000_000, 6), (frame, 3_000_000, 4),      # a replay, an old index
                (frame, 1_500_000, 7),                             # time ran back
                (np.zeros((120, 160), np.uint16), 4_000_000, 8)]   # not the camera's size
        for pix, t_ns, index in sent:
            pub.put(core.encode_frame_message(pix, t_ns, index))
            time.sleep(0.05)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            st = _status(secure_cell["supervisor"], keys)
            if st["frames_out_of_order"] + st["bad_frames"] >= 4:
                break
            time.sleep(0.05)
        assert (st["frames_out_of_order"], st["bad_frames"], st["measurement"]["frames_in"]) == (3, 1, 2)
        pub.undeclare()
    finally:
        twin.close()
