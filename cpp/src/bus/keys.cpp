#include "arcloop/bus/keys.h"

#include <cctype>
#include <limits>
#include <utility>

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

constexpr std::string_view kLayerChunk = "/layer/";
constexpr std::string_view kHeightsChunk = "/heights";
}  // namespace

Keys::Keys(std::string cell) : cell_(std::move(cell)) {
  ARCLOOP_THROW_UNLESS(IsKeyChunk(cell_), "cell name '", cell_,
                       "' must be non-empty and use only letters, digits, '_' and '-'");
}

std::string Keys::Root() const { return "arcloop/" + cell_; }

std::string Keys::Alive(const std::string& who) const { return Root() + "/alive/" + who; }
std::string Keys::DaemonAlive() const { return Alive("daemon"); }
std::string Keys::SupervisorAlive() const { return Alive("supervisor"); }
std::string Keys::TwinAlive() const { return Alive("twin"); }

std::string Keys::DaemonStatus() const { return Root() + "/daemon/status"; }
std::string Keys::DaemonStats() const { return Root() + "/daemon/stats"; }
std::string Keys::DaemonLayer() const { return Root() + "/daemon/layer"; }
std::string Keys::RobotState() const { return Root() + "/robot/state"; }
std::string Keys::CameraFrame() const { return Root() + "/camera/frame"; }
std::string Keys::CameraControl() const { return Root() + "/camera/control"; }
std::string Keys::CameraPreview() const { return Root() + "/camera/preview"; }
std::string Keys::FlameObservation() const { return Root() + "/flame/observation"; }
std::string Keys::LayerHeights(int layer) const {
  return Root() + std::string(kLayerChunk) + std::to_string(layer) + std::string(kHeightsChunk);
}
std::string Keys::LayerHeightsAll() const {
  return Root() + std::string(kLayerChunk) + "*" + std::string(kHeightsChunk);
}

std::optional<int> Keys::LayerOfHeightsKey(std::string_view key) const {
  const std::string prefix = Root() + std::string(kLayerChunk);
  if (key.size() <= prefix.size() + kHeightsChunk.size() || key.substr(0, prefix.size()) != prefix ||
      key.substr(key.size() - kHeightsChunk.size()) != kHeightsChunk)
    return std::nullopt;
  const std::string_view digits = key.substr(prefix.size(), key.size() - prefix.size() - kHeightsChunk.size());
  // A layer number: decimal digits only (the text LayerHeights writes), no sign, no overflow.
  long long n = 0;
  for (char c : digits) {
    if (c < '0' || c > '9') return std::nullopt;
    n = 10 * n + (c - '0');
    if (n > std::numeric_limits<int>::max()) return std::nullopt;
  }
  return static_cast<int>(n);
}

std::string Keys::SpeedPlan() const { return Root() + "/speed/plan"; }
std::string Keys::BuildStatus() const { return Root() + "/build/status"; }
std::string Keys::TwinState() const { return Root() + "/twin/state"; }
std::string Keys::TwinStatus() const { return Root() + "/twin/status"; }

}  // namespace arcloop
