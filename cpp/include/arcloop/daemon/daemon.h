#pragma once
// The daemon's wiring: what arcloopd declares on the bus and the services it runs.
// Construct with an open bus; Stop() (or destruction) undeclares everything.
#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <thread>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "arcloop/bus/bus.h"
#include "arcloop/bus/keys.h"
#include "arcloop/dx200/dx200_state.h"
#include "arcloop/daemon/cell_config.h"
#include "arcloop/daemon/camera_source.h"
#include "arcloop/daemon/genicam_source.h"
#include "arcloop/daemon/hses_state_poller.h"
#include "arcloop/daemon/layer_monitor.h"
#include "arcloop/daemon/speed_service.h"
#include "arcloop/daemon/state_receiver.h"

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
  /// The UDP port the state stream is read on (controller.state_port; 0 picks one); 0 with
  /// controller.protocol hses.
  int state_port() const { return state_receiver_ ? state_receiver_->port() : 0; }
  /// The HSES state poller (controller.protocol hses), else nullptr.
  const HsesStatePoller* hses_poller() const { return hses_poller_.get(); }

 private:
  // Camera model, cell model, measurement path and frame source from the config.
  void StartMeasurement();
  // The controller state source: the MotoPlus UDP stream or, with controller.protocol hses, the poller.
  void StartStateSource();
  // Non-real-time (telemetry thread): logs an HSES stall when it starts and ends.
  void WatchHses();
  // Real-time: called on the state thread for every packet. Never blocks.
  void OnState(double t_host_s, const Dx200State& state);
  // Non-real-time: publishes robot state (<= 50 Hz) and stats (1 Hz).
  void TelemetryLoop();
  // The camera's frame rate (a camera on the bus, camera.source.kind twin, with camera.source.idle_fps
  // > 0): fps while a layer is armed, idle_fps while none is. Under camera_rate_mu_; `republish`: say
  // the rate again although it did not change (a camera that joined late learns it).
  void SetCameraRateLocked(double fps, bool republish);
  // Telemetry thread: back to idle_fps once the armed layer has ended; the rate again every second.
  void WatchCameraRate(bool republish);

  Bus& bus_;
  CellConfig config_;
  Keys keys_;
  std::chrono::steady_clock::time_point started_;
  std::vector<std::unique_ptr<Declaration>> declarations_;
  std::unique_ptr<Publisher> robot_state_pub_;
  std::unique_ptr<Publisher> stats_pub_;
  SpeedService speed_service_;
  std::unique_ptr<LayerMonitor> monitor_;        // before the receivers that feed it
  std::unique_ptr<Declaration> frame_subscription_;
  std::unique_ptr<CameraSource> camera_source_;
  const GenicamSource* genicam_{nullptr};  // camera_source_ when it is a GigE Vision camera (its status)
  std::unique_ptr<StateReceiver> state_receiver_;
  std::unique_ptr<HsesStatePoller> hses_poller_;
  std::array<Eigen::VectorXd, 3> pulses_per_degree_;  // of the cell model, by Machine
  bool hses_stalled_{false};
  double hses_stall_since_{0.0};
  std::atomic<long> bad_frames_{0};          ///< twin frames not decodable or not the camera's size
  std::atomic<long> frames_out_of_order_{0};  ///< twin frames whose index did not grow or time ran back
  std::int64_t last_frame_index_{-1};         ///< the frame callback's own (one callback at a time)
  std::int64_t last_frame_ns_{0};
  std::atomic<long> speed_queries_{0};  ///< speed/plan queries received (answered or refused)
  std::atomic<long> layer_queries_{0};  ///< daemon/layer queries received (armed or refused)

  // Arming a layer and the idle switch both take camera_rate_mu_, so a layer armed just after the
  // telemetry thread looked is never left at the idle rate.
  std::mutex camera_rate_mu_;
  std::unique_ptr<Publisher> camera_control_pub_;  // arcloop/<cell>/camera/control; null: no rate control
  double camera_fps_{30.0};       ///< camera.source.fps: frames/s while a layer is armed
  double camera_idle_fps_{0.0};   ///< camera.source.idle_fps: frames/s while none is (0: no control)
  double camera_rate_now_{0.0};   ///< the rate last asked (0: none yet)
  std::atomic<long> camera_rate_changes_{0};

  // The previews (live.preview_every > 0, a twin source): every Nth accepted frame, republished as it came
  // (the frame callback's own counter; one callback at a time).
  std::unique_ptr<Publisher> preview_pub_;
  long preview_every_{0};
  long preview_count_{0};
  std::atomic<long> previews_{0};

  // Latest controller state: written by the state thread (try-lock: a busy slot skips one
  // packet rather than block), read by the telemetry thread.
  std::mutex latest_mu_;
  Dx200State latest_;
  double latest_t_{0.0};
  long latest_seq_{0};

  std::atomic<bool> stopping_{false};
  std::mutex stop_mu_;
  std::condition_variable stop_cv_;
  std::thread telemetry_;
};

}  // namespace arcloop::daemon
