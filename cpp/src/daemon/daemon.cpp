#include "daemon.h"

#include <unistd.h>

#include "arcloop/version.h"

namespace arcloop::daemon {

Daemon::Daemon(Bus& bus, CellConfig config)
    : bus_(bus), config_(std::move(config)), keys_(config_.cell), started_(std::chrono::steady_clock::now()) {
  declarations_.push_back(bus_.DeclareQueryable(keys_.DaemonStatus(), [this](const Query&) {
    return QueryAnswer{Status().dump()};
  }));
  // The token last: once it is visible, every service above answers.
  declarations_.push_back(bus_.DeclareLivelinessToken(keys_.Alive("daemon")));
}

Daemon::~Daemon() { Stop(); }

nlohmann::json Daemon::Status() const {
  const double uptime = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  return {{"name", "arcloopd"},
          {"version", Version()},
          {"cell", config_.cell},
          {"pid", static_cast<long>(::getpid())},
          {"uptime_s", uptime},
          {"config", config_.source},
          {"config_digest", config_.digest}};
}

void Daemon::Stop() {
  // Token first, so peers see the daemon go before its services stop answering.
  for (auto it = declarations_.rbegin(); it != declarations_.rend(); ++it) (*it)->Undeclare();
  declarations_.clear();
}

}  // namespace arcloop::daemon
