#pragma once
// Bus on Zenoh through the embedded CPython and the eclipse-zenoh package (docs/protocol.md).
// Needs a live EmbeddedPython for its whole life. It holds the GIL only to call Zenoh;
// receive threads block in channel handlers (which release the GIL) and run the C++
// callbacks with the GIL released; Close() undeclares and drops every Python object.
#include <memory>
#include <string>
#include <vector>

#include "arcloop/bus/bus.h"

namespace arcloop {

/// The `zenoh:` section of the cell config (README "Config").
struct ZenohOptions {
  std::string mode{"peer"};              ///< peer | client | router
  std::vector<std::string> listen;       ///< endpoints, e.g. "tcp/127.0.0.1:7447"
  std::vector<std::string> connect;      ///< endpoints to connect to
  bool multicast_scouting{false};        ///< UDP multicast discovery (off in tests)
  int retry_max_ms{1000};                ///< longest wait between reconnection attempts (ms)
  /// The whole Zenoh config as JSON, built by arcloop.bus.session.zenoh_config_dict (mutual TLS and
  /// access control on a tls/ cell, docs/reliability.md). When set, it is used as is and the fields
  /// above are only descriptive; the daemon always sets it (the one place a session's config is built).
  /// Empty: a plain session from the fields above (the bus's own tests).
  std::string config_json;
};

/// Opens a Zenoh session. Throws std::runtime_error with Zenoh's message on failure.
std::unique_ptr<Bus> OpenZenohBus(const ZenohOptions& options);

}  // namespace arcloop
