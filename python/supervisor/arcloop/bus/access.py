"""Who may do what on the cell's Zenoh network: the access-control rules of the listening session.

The daemon listens and every other process connects to it (the twin, a supervisor, a viewer), so
the daemon's session is where each peer's messages enter the cell; its access control admits a
message by the common name of the peer's mutual-TLS certificate (``arcloop.bus.certs``) and
denies everything else (``default_permission: deny``):

- ``supervisor``: queries every key (``speed/plan``, ``daemon/layer`` arms a layer, the twin's
  state), publishes ``build/status``, declares ``alive/supervisor``;
- ``twin``: publishes ``camera/frame``, serves (queryable + replies) ``twin/state`` and
  ``twin/status``, declares ``alive/twin``;
- ``viewer``: subscribes and queries the read-only keys (``daemon/status``, ``layer/*/heights``,
  ``twin/status``); it cannot publish, arm a layer or ask for a plan;
- ``daemon``: the same as the supervisor and the twin together (a second daemon, e.g. a cell whose
  router is another process);
- every identity of the cell may subscribe to any key (they all read), and the listening session sends
  every identity what it subscribed to (egress is open to the cell's certificates).

A peer with no certificate of the cell's CA never gets a link (the TLS handshake fails); one with
a certificate of another common name gets no permission. docs/reliability.md has the threat model.
"""
from __future__ import annotations

from typing import Any

#: Every Zenoh message kind the access control knows (zenoh 1.x).
_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]
_READ_MESSAGES = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]

#: The keys (under arcloop/<cell>/) a viewer may query: state that arming or planning does not change.
_VIEWER_QUERIES = ["daemon/status", "layer/*/heights", "twin/status"]


def access_control(cell: str) -> dict[str, Any]:
    """The ``access_control`` section of the listening session's Zenoh config for cell ``cell``."""
    root = f"arcloop/{cell}"

    def rule(rid: str, messages: list[str], keys: list[str], flows: tuple[str, ...] = ("ingress",)) -> dict:
        return {"id": rid, "messages": messages, "flows": list(flows), "permission": "allow",
                "key_exprs": [f"{root}/{k}" for k in keys]}

    rules = [
        rule("read", _READ_MESSAGES, ["**"]),
        rule("deliver", _ALL_MESSAGES, ["**"], flows=("egress",)),
        rule("viewer_query", ["query"], _VIEWER_QUERIES),
        rule("supervisor_query", ["query"], ["**"]),
        rule("supervisor_publish", ["put"], ["build/status"]),
        rule("supervisor_alive", ["liveliness_token"], ["alive/supervisor"]),
        rule("twin_publish", ["put"], ["camera/frame"]),
        rule("twin_serve", ["declare_queryable", "reply"], ["twin/state", "twin/status"]),
        rule("twin_alive", ["liveliness_token"], ["alive/twin"]),
        rule("daemon_all", _ALL_MESSAGES, ["**"]),
    ]
    subjects = [{"id": s, "cert_common_names": [s]} for s in ("daemon", "supervisor", "twin", "viewer")]
    subjects.append({"id": "cell", "cert_common_names": ["daemon", "supervisor", "twin", "viewer"]})
    policies = [
        {"id": "everyone_reads", "rules": ["read", "deliver"], "subjects": ["cell"]},
        {"id": "viewer", "rules": ["viewer_query"], "subjects": ["viewer"]},
        {"id": "supervisor", "rules": ["supervisor_query", "supervisor_publish", "supervisor_alive"],
         "subjects": ["supervisor"]},
        {"id": "twin", "rules": ["twin_publish", "twin_serve", "twin_alive"], "subjects": ["twin"]},
        {"id": "daemon", "rules": ["daemon_all"], "subjects": ["daemon"]},
    ]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
