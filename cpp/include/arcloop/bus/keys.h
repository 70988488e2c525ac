#pragma once
// Keys: the one builder of every Zenoh key expression under `arcloop/<cell>/...` (docs: README
// "Zenoh keys"). The daemon, the supervisor and the twin all use it (Python: arcloop.bus.keys.Keys,
// the binding of this class), so a key's text is written here and nowhere else.
// Not on the per-frame path: the builders allocate; build a key once and keep the string.
#include <optional>
#include <string>
#include <string_view>

namespace arcloop {

class Keys {
 public:
  /// Throws InvalidArgument unless `cell` is non-empty letters, digits, '_' and '-' (one key chunk).
  explicit Keys(std::string cell);
  const std::string& cell() const { return cell_; }
  std::string Root() const;                         ///< arcloop/<cell>

  // Liveliness tokens: one per participant of the cell.
  std::string Alive(const std::string& who) const;  ///< arcloop/<cell>/alive/<who>
  std::string DaemonAlive() const;                  ///< arcloop/<cell>/alive/daemon (arcloopd)
  std::string SupervisorAlive() const;              ///< arcloop/<cell>/alive/supervisor (a build)
  std::string TwinAlive() const;                    ///< arcloop/<cell>/alive/twin (the digital twin)

  // The daemon.
  std::string DaemonStatus() const;      ///< arcloop/<cell>/daemon/status (queryable, JSON)
  std::string DaemonStats() const;       ///< arcloop/<cell>/daemon/stats (publication, JSON)
  std::string DaemonLayer() const;       ///< arcloop/<cell>/daemon/layer (queryable: arm a layer, JSON)
  std::string RobotState() const;        ///< arcloop/<cell>/robot/state (publication, JSON)
  std::string CameraFrame() const;       ///< arcloop/<cell>/camera/frame (publication, frame message)
  /// arcloop/<cell>/camera/control (publication by the daemon, JSON {"fps": frames/s}: the rate it asks
  /// of a camera on the bus, the twin's)
  std::string CameraControl() const;
  /// arcloop/<cell>/camera/preview (publication by the daemon, frame message: every Nth camera frame it
  /// took, live.preview_every; what the live view and the recording read)
  std::string CameraPreview() const;
  std::string FlameObservation() const;  ///< arcloop/<cell>/flame/observation (publication, JSON)
  std::string LayerHeights(int layer) const;  ///< arcloop/<cell>/layer/<n>/heights (publication + queryable)
  std::string LayerHeightsAll() const;        ///< arcloop/<cell>/layer/*/heights (every layer's heights)
  /// The layer n of a concrete key arcloop/<cell>/layer/<n>/heights, or nullopt for any other key.
  std::optional<int> LayerOfHeightsKey(std::string_view key) const;
  std::string SpeedPlan() const;         ///< arcloop/<cell>/speed/plan (queryable, JSON)

  // The supervisor and the twin.
  std::string BuildStatus() const;       ///< arcloop/<cell>/build/status (publication, JSON per layer)
  std::string TwinState() const;         ///< arcloop/<cell>/twin/state (queryable: the plant's state, npz)
  std::string TwinStatus() const;        ///< arcloop/<cell>/twin/status (queryable, JSON)

  bool operator==(const Keys& other) const { return cell_ == other.cell_; }
  bool operator!=(const Keys& other) const { return !(*this == other); }

 private:
  std::string cell_;
};

}  // namespace arcloop
