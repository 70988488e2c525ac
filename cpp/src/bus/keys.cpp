#include <cctype>
#include <utility>

#include "arcloop/bus/bus.h"
#include "arcloop/util/throw.h"

namespace arcloop {

namespace {
bool IsKeyChunk(const std::string& s) {
  if (s.empty()) return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-')) return false;
  }
  return true;
}
}  // namespace

Keys::Keys(std::string cell) : cell_(std::move(cell)) {
  ARCLOOP_THROW_UNLESS(IsKeyChunk(cell_), "cell name '", cell_,
                       "' must be non-empty and use only letters, digits, '_' and '-'");
}

std::string Keys::Root() const { return "arcloop/" + cell_; }
std::string Keys::Alive(const std::string& who) const { return Root() + "/alive/" + who; }
std::string Keys::DaemonStatus() const { return Root() + "/daemon/status"; }
std::string Keys::DaemonStats() const { return Root() + "/daemon/stats"; }
std::string Keys::RobotState() const { return Root() + "/robot/state"; }
std::string Keys::CameraFrame() const { return Root() + "/camera/frame"; }
std::string Keys::FlameObservation() const { return Root() + "/flame/observation"; }
std::string Keys::LayerHeights(int layer) const { return Root() + "/layer/" + std::to_string(layer) + "/heights"; }
std::string Keys::SpeedPlan() const { return Root() + "/speed/plan"; }
std::string Keys::BuildStatus() const { return Root() + "/build/status"; }

}  // namespace arcloop
