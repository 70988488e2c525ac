#pragma once
// The daemon's real-time measurement path, one layer at a time:
//
//   state stream -> joint states (JointStateBuffer) + job lines (JobLineTimeline)
//   camera frames -> flame (FlameTracker) -> height (HeightEstimator, joints interpolated to
//   the frame's time) -> segment (job line at the frame's time, SegmentLines) -> SegmentAggregator
//   job end (RUNNING falls) -> per-segment heights on arcloop/<cell>/layer/<n>/heights
//
// Threads: the state thread calls OnState (real time); one frame thread owns the tracker,
// the estimator and the active layer's aggregator (real time: no allocation, no blocking
// lock, no throw, no I/O); a publish thread turns observations and finished layers into JSON
// and publishes them (not real time). The frame and state threads hand data to it through
// preallocated rings and atomic pointers and count what they have to drop.
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "arcloop/bus/bus.h"
#include "arcloop/bus/keys.h"
#include "arcloop/camera/camera_model.h"
#include "arcloop/camera/part_intensity.h"
#include "arcloop/dx200/dx200_state.h"
#include "arcloop/flame/flame_tracker.h"
#include "arcloop/height/height_estimator.h"
#include "arcloop/dx200/joint_state_buffer.h"
#include "arcloop/kinematics/kinematics.h"
#include "arcloop/height/segment_aggregator.h"
#include "arcloop/daemon/frame_queue.h"
#include "arcloop/daemon/job_line_timeline.h"

namespace arcloop::daemon {

/// Which clock frames and joint states are fused in.
enum class FusionClock {
  kHost,        ///< both stamped on arrival with the daemon's steady clock (a real camera)
  kController,  ///< joint states by the controller clock (ms), frames by their header time (the twin)
};

struct LayerMonitorOptions {
  int queue_capacity{64};
  DropPolicy drop_policy{DropPolicy::kDropNewest};
  FusionClock clock{FusionClock::kHost};
  double max_joint_gap_s{0.1};      ///< largest state-stream gap interpolated across (s)
  double max_joint_hold_s{0.02};    ///< a frame up to this much newer than the last state uses it (s)
  double max_joint_wait_s{0.25};    ///< wall time a frame waits for the state stream to reach its time (s)
  double finish_grace_s{0.25};      ///< wall time to wait for late frames after the job ends (s)
  int keep_layers{32};              ///< finished layers kept queryable
  int observation_ring{4096};       ///< observations buffered for publication
  int rotation_deg{0};              ///< clockwise rotation the camera source applied; undone before tracking
  int bit_depth{16};                ///< expected pixel depth (8 or 16); other frames are counted and skipped
  double timestamp_offset_s{0.0};   ///< added to a frame's time to get its exposure time (s, host clock)
  bool publish_observations{true};  ///< flame/observation: every frame's, a JSON array every 20 ms
  FlameTrackerOptions tracker;
  HeightEstimatorOptions height;
  SegmentAggregatorOptions aggregation;
};

/// What one processed frame gave: the "status" of its arcloop/<cell>/flame/observation message,
/// published as the integer value.
enum class ObservationStatus : int {
  kNoFlame = 0,     ///< no flame in the frame
  kFlame = 1,       ///< flame at (u, v), no height: no layer armed, no joint state, no ray, degenerate
  kHeight = 2,      ///< a height whose ray meets the torch axis within max_ray_axis_distance
  kPoorHeight = 3,  ///< a height whose ray misses the torch axis by more (HeightStatus::kPoorQuality)
};
/// "no_flame", "flame", "height", "poor_height".
const char* ToString(ObservationStatus status);

class LayerMonitor {
 public:
  LayerMonitor(const LayerMonitor&) = delete;
  LayerMonitor& operator=(const LayerMonitor&) = delete;
  LayerMonitor(Bus& bus, const Keys& keys, const CellModel& cell, const CameraModel& camera,
               const LayerMonitorOptions& options);
  ~LayerMonitor();

  /// Real time (state thread): joints into the buffer, job line into the timeline, job end detection.
  void OnState(double t_host_s, const Dx200State& state);
  /// The queue camera sources push into.
  FrameQueue& queue() { return queue_; }
  const LayerMonitorOptions& options() const { return options_; }

  /// Not real time (a bus thread): arms the next layer. `spec` (JSON): "layer", "job",
  /// "segment_lines" [[job, line], ...] (segment k is driven by that job line), "axis_point_mm" [3]
  /// and "axis_dir" [3] (the rotation axis in P), "layer_angle_rad" (theta), "base_thickness_mm",
  /// "X_SP" (4x4 row-major: the part frame on the table, mm), optional "height_offset_mm"
  /// (subtracted from every height). Throws InvalidArgument naming the field.
  nlohmann::json BeginLayer(const nlohmann::json& spec);
  /// Whether a layer is armed and not ended yet (any thread).
  bool armed() const { return armed_layer_.load(std::memory_order_acquire) >= 0; }
  /// The finished layer's heights, if kept (not real time).
  std::optional<nlohmann::json> Heights(int layer) const;
  /// Counters and latency percentiles (not real time).
  nlohmann::json Stats() const;
  void Stop();

 private:
  struct ActiveLayer;
  struct Observation {
    double t{0}, u{0}, v{0}, height{0}, quality{0};
    std::int64_t frame{0};
    int layer{-1}, segment{-1}, area{0};
    ObservationStatus status{ObservationStatus::kNoFlame};
  };
  void FrameLoop();
  void PublishLoop();
  // False: the joint states do not reach the frame's time yet (the state stream is behind the
  // camera); the frame stays in the queue and is tried again.
  bool ProcessFrame(const Frame& frame, ActiveLayer* layer);
  void RecordLatency(int stage, double seconds);

  Bus& bus_;
  Keys keys_;
  LayerMonitorOptions options_;
  FrameQueue queue_;
  JointStateBuffer joints_;
  FlameTracker tracker_;
  CellModel cell_;
  CameraModel camera_;
  cv::Mat rotated_;  // frame thread: the frame rotated back (buffer reused)
  PartIntensityMeter part_intensity_;  // frame thread: frames between layers (the interpass rule)
  std::atomic<double> idle_intensity_{std::numeric_limits<double>::quiet_NaN()};  // counts
  std::atomic<double> idle_intensity_t_{0.0};  // the frame's time (s, joint-state clock)
  std::atomic<long> idle_frames_{0};
  // The latest frame and joint state, for commissioning (arcloop cell check): size, depth, times (s,
  // fusion clock; arrival on the host steady clock).
  std::atomic<int> last_width_{0}, last_height_{0}, last_depth_bits_{0};
  std::atomic<double> last_frame_t_{0.0}, last_frame_arrival_{0.0}, last_state_t_{0.0};
  std::unique_ptr<Publisher> observation_pub_;
  std::unique_ptr<Declaration> heights_queryable_;

  JobLineTimeline timeline_;  // writer: state thread; reader: frame thread

  // Job-end detection (state thread), consumed by the frame thread.
  std::atomic<int> armed_layer_{-1};
  // The armed job's segment lines: only a running state on one of them starts the layer, so the last
  // RUNNING packets of the job before it (the camera robot's, still in flight when the layer is armed)
  // cannot start and at once end it with no frames.
  std::atomic<int> armed_first_line_{0}, armed_last_line_{0};
  std::atomic<bool> saw_running_{false};
  std::atomic<int> ended_layer_{-1};
  std::atomic<double> ended_at_{0.0};
  bool prev_running_{false};  // state thread only

  // Layer hand-offs.
  std::atomic<ActiveLayer*> pending_{nullptr};   // bus thread -> frame thread
  std::atomic<ActiveLayer*> finished_{nullptr};  // frame thread -> publish thread
  std::unique_ptr<ActiveLayer> active_;          // frame thread only

  // Observation ring (frame thread -> publish thread).
  std::vector<Observation> obs_ring_;
  std::atomic<std::uint64_t> obs_head_{0}, obs_tail_{0};

  // Latencies (s) per stage: 0 queue wait, 1 tracking, 2 height, 3 total.
  static constexpr int kStages = 4;
  static constexpr int kLatencyRing = 4096;
  std::unique_ptr<std::atomic<float>[]> latency_;
  std::atomic<std::uint64_t> latency_count_[kStages] = {};

  // Counters.
  double waiting_since_{0.0};  // frame thread: when the frame at the queue's front started waiting
  std::atomic<long> frames_waited_{0};
  std::atomic<long> frames_processed_{0}, detections_{0}, heights_ok_{0}, no_segment_{0}, no_joints_{0},
      observations_dropped_{0}, layers_finished_{0}, frames_between_layers_{0}, frames_wrong_depth_{0};

  // Finished layers (publish thread writes, bus threads read).
  mutable std::mutex heights_mu_;
  std::map<int, nlohmann::json> heights_;

  std::atomic<bool> stop_{false};
  std::mutex publish_mu_;
  std::condition_variable publish_cv_;
  std::thread frame_thread_;
  std::thread publish_thread_;
};

}  // namespace arcloop::daemon
