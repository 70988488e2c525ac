"""The Zenoh key builder of the cell: ``Keys(cell)`` is the C++ ``arcloop::Keys``
(cpp/include/arcloop/bus/keys.h) bound as ``arcloop.core.Keys``, the one place a key's text is
written; the daemon uses the same class. README "Zenoh keys" lists the keys with their payloads.

    keys = Keys("twin")
    keys.daemon_status             # "arcloop/twin/daemon/status"
    keys.layer_heights(3)          # "arcloop/twin/layer/3/heights"
    keys.layer_of_heights_key(k)   # 3 for that key, None for any other

Keys are immutable, equal and hashed by cell, and picklable; a cell name that is not one key
chunk (letters, digits, '_', '-') raises ValueError.
"""
from __future__ import annotations

from arcloop import core

Keys = core.Keys

__all__ = ["Keys"]
