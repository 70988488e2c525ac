#pragma once
// The daemon's wiring: what arcloopd declares on the bus and the services it runs.
// Construct with an open bus; Stop() (or destruction) undeclares everything.
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "arcloop/bus.h"
#include "cell_config.h"

namespace arcloop::daemon {

class Daemon {
 public:
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  /// Declares the liveliness token arcloop/<cell>/alive/daemon and the queryables.
  Daemon(Bus& bus, CellConfig config);
  ~Daemon();

  /// The JSON answered on arcloop/<cell>/daemon/status.
  nlohmann::json Status() const;
  /// Undeclares everything this daemon declared. Idempotent.
  void Stop();

 private:
  Bus& bus_;
  CellConfig config_;
  Keys keys_;
  std::chrono::steady_clock::time_point started_;
  std::vector<std::unique_ptr<Declaration>> declarations_;
};

}  // namespace arcloop::daemon
