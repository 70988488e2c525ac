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
};

/// Opens a Zenoh session. Throws std::runtime_error with Zenoh's message on failure.
std::unique_ptr<Bus> OpenZenohBus(const ZenohOptions& options);

}  // namespace arcloop
