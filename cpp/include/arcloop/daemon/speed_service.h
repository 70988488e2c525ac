#pragma once
// The daemon's speed-profile service: the queryable arcloop/<cell>/speed/plan.
// Request and reply are JSON (README "Zenoh keys"); one optimizer per segment count is kept,
// so consecutive layers warm-start from the previous layer's active set.
#include <map>
#include <memory>
#include <mutex>

#include <nlohmann/json.hpp>

#include "arcloop/optimizer/speed_optimizer.h"

namespace arcloop::daemon {

class SpeedService {
 public:
  /// Solves one request. Throws InvalidArgument naming the field for a bad request (the bus
  /// turns it into an error reply). Not real-time (parses JSON); the solve itself allocates
  /// nothing once an optimizer of that size exists.
  nlohmann::json Solve(const nlohmann::json& request);
  /// Requests answered so far.
  long solved() const;

 private:
  mutable std::mutex mu_;
  std::map<int, std::unique_ptr<SpeedOptimizer>> optimizers_;
  long solved_{0};
};

}  // namespace arcloop::daemon
