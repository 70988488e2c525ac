#pragma once
// The daemon's view of the cell config. The file is parsed and validated by the one
// schema in python/supervisor/arcloop/config.py (run in the embedded interpreter), so the
// daemon and the supervisor can never disagree about what a file means.
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "arcloop/bus/zenoh_bus.h"

namespace arcloop::daemon {

/// A config file that does not match the schema; what() names the file and the key.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CellConfig {
  std::string cell;         ///< the <cell> of arcloop/<cell>/...
  ZenohOptions zenoh;       ///< the zenoh: section
  std::string digest;       ///< sha256 of the resolved config
  std::string source;       ///< absolute path of the file
  nlohmann::json raw;       ///< every resolved value, for sections read by later stages
};

/// Loads `path` through arcloop.config (needs a running EmbeddedPython). Throws
/// ConfigError for a bad file and std::runtime_error when arcloop cannot be imported.
CellConfig LoadCellConfig(const std::string& path);

}  // namespace arcloop::daemon
