#include "arcloop/daemon/layer_monitor.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>

#include "arcloop/util/log.h"
#include "arcloop/util/throw.h"
#include "arcloop/daemon/message_limits.h"
#include "arcloop/daemon/steady_clock.h"

namespace arcloop::daemon {

// Everything the frame thread needs for one layer, allocated by the thread that arms it.
struct LayerMonitor::ActiveLayer {
  int layer{-1};
  std::string job;
  SegmentLines segments;  // which segment each job line drives
  PolarFlattening flattening;
  double height_offset{0.0};
  std::unique_ptr<HeightEstimator> estimator;  // with this part's X_SP
  SegmentAggregator aggregator;
  long frames{0};
  long observations{0};
  double armed_at{0.0};
  double ended_at{0.0};       // host time the frame thread saw the job end
  ActiveLayer(int n, const SegmentAggregatorOptions& o) : aggregator(n, o) {}
};

namespace {

Eigen::Vector3d Vec3(const nlohmann::json& j, const char* name) {
  ARCLOOP_THROW_UNLESS(j.is_array() && j.size() == 3, "layer: '", name, "' must be [x, y, z]");
  return {j[0].get<double>(), j[1].get<double>(), j[2].get<double>()};
}

double Percentile(std::vector<float>& v, double p) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(p * (v.size() - 1) + 0.5));
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return v[k];
}

nlohmann::json NumberOrNull(double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(); }

Eigen::Isometry3d Pose4x4(const nlohmann::json& j, const char* name) {
  ARCLOOP_THROW_UNLESS(j.is_array() && j.size() == 4, "layer: '", name, "' must be a 4x4 matrix");
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r) {
    ARCLOOP_THROW_UNLESS(j[r].is_array() && j[r].size() == 4, "layer: '", name, "' must be a 4x4 matrix");
    for (int c = 0; c < 4; ++c) m(r, c) = j[r][c].get<double>();
  }
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.matrix() = m;
  ARCLOOP_THROW_UNLESS((X.linear() * X.linear().transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-6,
                       "layer: '", name, "' is not a rigid transform");
  return X;
}

}  // namespace

const char* ToString(ObservationStatus status) {
  switch (status) {
    case ObservationStatus::kNoFlame: return "no_flame";
    case ObservationStatus::kFlame: return "flame";
    case ObservationStatus::kHeight: return "height";
    case ObservationStatus::kPoorHeight: return "poor_height";
  }
  return "?";
}

LayerMonitor::LayerMonitor(Bus& bus, const Keys& keys, const CellModel& cell, const CameraModel& camera,
                           const LayerMonitorOptions& options)
    : bus_(bus),
      keys_(keys),
      options_(options),
      queue_(options.queue_capacity, options.drop_policy),
      joints_(1024),
      tracker_(options.tracker),
      cell_(cell),
      camera_(camera),
      obs_ring_(static_cast<size_t>(options.observation_ring)),
      latency_(new std::atomic<float>[kStages * kLatencyRing]) {
  options_.aggregation.Validate();
  for (int i = 0; i < kStages * kLatencyRing; ++i) latency_[i] = 0.0f;
  if (options_.publish_observations)
    observation_pub_ = bus_.DeclarePublisher(keys_.FlameObservation(), Delivery::kBestEffort);
  heights_queryable_ = bus_.DeclareQueryable(keys_.LayerHeightsAll(), [this](const Query& q) {
    const std::optional<int> parsed = keys_.LayerOfHeightsKey(q.key);
    ARCLOOP_THROW_UNLESS(parsed.has_value(), "heights: unexpected key ", q.key);
    const int layer = *parsed;
    auto h = Heights(layer);
    if (!h) throw std::runtime_error("layer " + std::to_string(layer) + ": no heights (not finished or too old)");
    return QueryAnswer{h->dump()};
  });
  frame_thread_ = std::thread([this] { FrameLoop(); });
  publish_thread_ = std::thread([this] { PublishLoop(); });
}

LayerMonitor::~LayerMonitor() { Stop(); }

void LayerMonitor::Stop() {
  if (stop_.exchange(true)) return;
  queue_.Notify();
  publish_cv_.notify_all();
  if (frame_thread_.joinable()) frame_thread_.join();
  if (publish_thread_.joinable()) publish_thread_.join();
  if (heights_queryable_) heights_queryable_->Undeclare();
  if (observation_pub_) observation_pub_->Undeclare();
  delete pending_.exchange(nullptr);
  delete finished_.exchange(nullptr);
}

// ---- state thread --------------------------------------------------------------------------

void LayerMonitor::OnState(double t_host_s, const Dx200State& s) {
  const double t = options_.clock == FusionClock::kController ? s.clock * 1e-3 : t_host_s;
  CellJoints q;
  q.segment<6>(0) = s.Robot1Rad();
  q.segment<6>(6) = s.Robot2Rad();
  q.segment<2>(12) = s.StationRad();
  joints_.Push(t, q);
  timeline_.Push(t, s.running() ? s.job_line : JobLineTimeline::kNoLine);
  last_state_t_.store(t, std::memory_order_relaxed);

  const bool running = s.running();
  const int armed = armed_layer_.load(std::memory_order_acquire);
  if (armed >= 0) {
    if (running) {
      if (s.job_line >= armed_first_line_.load(std::memory_order_relaxed) &&
          s.job_line <= armed_last_line_.load(std::memory_order_relaxed))
        saw_running_.store(true, std::memory_order_release);
    } else if (prev_running_ && saw_running_.load(std::memory_order_acquire)) {
      ended_at_.store(t, std::memory_order_relaxed);
      ended_layer_.store(armed, std::memory_order_release);
      armed_layer_.store(-1, std::memory_order_release);
      saw_running_.store(false, std::memory_order_release);
    }
  }
  prev_running_ = running;
}

// ---- bus thread: arming a layer ----------------------------------------------------------------

nlohmann::json LayerMonitor::BeginLayer(const nlohmann::json& spec) {
  ARCLOOP_THROW_UNLESS(spec.is_object(), "layer: expected a JSON object");
  for (const char* k : {"layer", "job", "segment_lines", "axis_point_mm", "axis_dir", "layer_angle_rad",
                        "base_thickness_mm", "X_SP"})
    ARCLOOP_THROW_UNLESS(spec.contains(k), "layer: '", k, "' is required");
  const auto& lines = spec.at("segment_lines");
  ARCLOOP_THROW_UNLESS(lines.is_array() && !lines.empty(), "layer: 'segment_lines' must be a non-empty array");
  CheckSegmentCount(lines.size(), "layer: 'segment_lines'");
  const std::string main_job = spec.at("job").get<std::string>();
  auto layer = std::make_unique<ActiveLayer>(static_cast<int>(lines.size()), options_.aggregation);
  layer->layer = spec.at("layer").get<int>();
  layer->job = main_job;
  std::vector<int> line_of_segment;
  for (size_t k = 0; k < lines.size(); ++k) {
    ARCLOOP_THROW_UNLESS(lines[k].is_array() && lines[k].size() == 2, "layer: segment_lines[", k,
                         "] must be [job, line]");
    line_of_segment.push_back(lines[k][1].get<int>());  // range-checked by SegmentLines
  }
  layer->segments = SegmentLines(line_of_segment);
  layer->flattening.p_PR_P = Vec3(spec.at("axis_point_mm"), "axis_point_mm");
  layer->flattening.axis_P = Vec3(spec.at("axis_dir"), "axis_dir");
  ARCLOOP_THROW_UNLESS(layer->flattening.axis_P.norm() > 1e-9, "layer: 'axis_dir' must not be zero");
  layer->flattening.axis_P.normalize();
  layer->flattening.theta = spec.at("layer_angle_rad").get<double>();
  layer->flattening.base_thickness = spec.at("base_thickness_mm").get<double>();
  layer->height_offset = spec.value("height_offset_mm", 0.0);
  HeightEstimatorOptions ho = options_.height;
  ho.X_SP = Pose4x4(spec.at("X_SP"), "X_SP");
  ho.base_thickness = 0.0;  // heights are flattened with PolarFlattening (the planner's convention)
  ho.height_offset = 0.0;
  layer->estimator = std::make_unique<HeightEstimator>(cell_, camera_, ho);
  layer->armed_at = SteadySeconds();
  // Hand over; a layer armed but never started is replaced (and freed here).
  delete pending_.exchange(layer.release(), std::memory_order_acq_rel);
  saw_running_.store(false, std::memory_order_release);
  ended_layer_.store(-1, std::memory_order_release);
  armed_first_line_.store(*std::min_element(line_of_segment.begin(), line_of_segment.end()),
                          std::memory_order_relaxed);
  armed_last_line_.store(*std::max_element(line_of_segment.begin(), line_of_segment.end()),
                         std::memory_order_relaxed);
  armed_layer_.store(spec.at("layer").get<int>(), std::memory_order_release);
  queue_.Notify();
  return {{"armed", spec.at("layer")}, {"segments", lines.size()}};
}

std::optional<nlohmann::json> LayerMonitor::Heights(int layer) const {
  std::lock_guard<std::mutex> lock(heights_mu_);
  auto it = heights_.find(layer);
  if (it == heights_.end()) return std::nullopt;
  return it->second;
}

// ---- frame thread ------------------------------------------------------------------------------

void LayerMonitor::RecordLatency(int stage, double seconds) {
  const std::uint64_t i = latency_count_[stage].fetch_add(1, std::memory_order_relaxed);
  latency_[stage * kLatencyRing + static_cast<int>(i % kLatencyRing)].store(static_cast<float>(seconds),
                                                                            std::memory_order_relaxed);
}

bool LayerMonitor::ProcessFrame(const Frame& frame, ActiveLayer* layer) {
  if (layer != nullptr) {
    // The frame may be newer than the last joint state (the stream and the camera travel apart):
    // wait for the stream, bounded, rather than hold stale joints.
    CellJoints q;
    const double t = frame.t_s + options_.timestamp_offset_s;
    if (joints_.Interpolate(t, &q, options_.max_joint_gap_s, options_.max_joint_hold_s) ==
        JointInterpolationStatus::kTooNew) {
      const double now = SteadySeconds();
      if (waiting_since_ == 0.0) waiting_since_ = now;
      if (now - waiting_since_ < options_.max_joint_wait_s) return false;
    }
    if (waiting_since_ != 0.0) frames_waited_.fetch_add(1, std::memory_order_relaxed);
    waiting_since_ = 0.0;
  }
  const double t0 = SteadySeconds();
  RecordLatency(0, t0 - frame.arrival_s);
  last_width_.store(frame.image.cols, std::memory_order_relaxed);
  last_height_.store(frame.image.rows, std::memory_order_relaxed);
  last_depth_bits_.store(frame.image.depth() == CV_16U ? 16 : frame.image.depth() == CV_8U ? 8 : 0,
                         std::memory_order_relaxed);
  last_frame_t_.store(frame.t_s, std::memory_order_relaxed);
  last_frame_arrival_.store(frame.arrival_s, std::memory_order_relaxed);
  const cv::Mat* image = &frame.image;
  if ((options_.bit_depth == 16) != (frame.image.depth() == CV_16U)) {
    // A misconfigured camera (8-bit display stream where raw counts were expected, or the
    // reverse): the thresholds would be wrong, so the frame is not used, and it shows in stats.
    frames_wrong_depth_.fetch_add(1, std::memory_order_relaxed);
    return true;
  }
  if (options_.rotation_deg != 0) {
    // Undo the source's clockwise rotation (the buffer is reused frame to frame).
    const int code = options_.rotation_deg == 90    ? cv::ROTATE_90_COUNTERCLOCKWISE
                     : options_.rotation_deg == 180 ? cv::ROTATE_180
                                                    : cv::ROTATE_90_CLOCKWISE;
    cv::rotate(frame.image, rotated_, code);
    image = &rotated_;
  }
  FlameDetection det;
  const FlameStatus fs = tracker_.Detect(*image, &det);
  const double t1 = SteadySeconds();
  RecordLatency(1, t1 - t0);
  frames_processed_.fetch_add(1, std::memory_order_relaxed);
  Observation obs;
  obs.t = frame.t_s;
  obs.frame = frame.index;
  if (fs == FlameStatus::kDetected) {
    detections_.fetch_add(1, std::memory_order_relaxed);
    obs.u = det.u;
    obs.v = det.v;
    obs.area = det.area;
    obs.status = ObservationStatus::kFlame;
    if (layer != nullptr) {
      obs.layer = layer->layer;
      const double t_exposure = frame.t_s + options_.timestamp_offset_s;
      const int seg = timeline_.SegmentAt(t_exposure, layer->segments);
      HeightObservation h;
      const HeightStatus hs = layer->estimator->EstimateAt(Eigen::Vector2d(det.u, det.v), t_exposure, joints_,
                                                           LayerFlattening{}, &h, options_.max_joint_gap_s,
                                                           options_.max_joint_hold_s);
      if (hs == HeightStatus::kNoJointState) no_joints_.fetch_add(1, std::memory_order_relaxed);
      if (hs == HeightStatus::kOk || hs == HeightStatus::kPoorQuality) {
        obs.height = layer->flattening.Height(h.p_PM_P) - layer->height_offset;
        h.height = obs.height;
        obs.quality = h.ray_axis_distance;
        obs.status = hs == HeightStatus::kOk ? ObservationStatus::kHeight : ObservationStatus::kPoorHeight;
        if (seg >= 0) {
          obs.segment = seg;
          layer->aggregator.Add(seg, h.height, h.ray_axis_distance);
          ++layer->observations;
          heights_ok_.fetch_add(1, std::memory_order_relaxed);
        } else {
          no_segment_.fetch_add(1, std::memory_order_relaxed);
        }
      }
      ++layer->frames;
    }
  }
  if (layer == nullptr) {
    frames_between_layers_.fetch_add(1, std::memory_order_relaxed);
    // Between layers the camera watches the part cool: the interpass rule waits on this.
    idle_intensity_.store(part_intensity_.Measure(*image), std::memory_order_relaxed);
    idle_intensity_t_.store(frame.t_s, std::memory_order_relaxed);
    idle_frames_.fetch_add(1, std::memory_order_relaxed);
  }
  RecordLatency(2, SteadySeconds() - t1);
  RecordLatency(3, SteadySeconds() - frame.arrival_s);
  if (observation_pub_) {
    const std::uint64_t tail = obs_tail_.load(std::memory_order_relaxed);
    if (tail - obs_head_.load(std::memory_order_acquire) < obs_ring_.size()) {
      obs_ring_[tail % obs_ring_.size()] = obs;
      obs_tail_.store(tail + 1, std::memory_order_release);
    } else {
      observations_dropped_.fetch_add(1, std::memory_order_relaxed);
    }
  }
  return true;
}

void LayerMonitor::FrameLoop() {
  while (!stop_.load(std::memory_order_relaxed)) {
    if (ActiveLayer* next = pending_.exchange(nullptr, std::memory_order_acq_rel)) {
      if (active_) {
        // A new layer before the old one ended (a job that never ran): publish what it has.
        delete finished_.exchange(active_.release(), std::memory_order_acq_rel);
        publish_cv_.notify_all();
      }
      active_.reset(next);
      tracker_.Reset();
    }
    const Frame* f = queue_.WaitFront(0.005);
    const int ended = ended_layer_.load(std::memory_order_acquire);
    if (active_ && ended == active_->layer) {
      const double end_t = ended_at_.load(std::memory_order_relaxed);
      if (active_->ended_at == 0.0) active_->ended_at = SteadySeconds();
      // Finish once the frames of the job are in: a frame after the end, or a quiet grace time.
      const bool late_frame = f != nullptr && f->t_s > end_t;
      const bool quiet = f == nullptr && SteadySeconds() - active_->ended_at > options_.finish_grace_s;
      if (late_frame || quiet) {
        ended_layer_.store(-1, std::memory_order_release);
        delete finished_.exchange(active_.release(), std::memory_order_acq_rel);
        publish_cv_.notify_all();
      }
    }
    if (f == nullptr) continue;
    if (!ProcessFrame(*f, active_.get())) {
      std::this_thread::sleep_for(std::chrono::microseconds(500));
      continue;  // the same frame again, once the state stream has caught up
    }
    queue_.Release();
    // No wake-up per frame: the publish thread takes the observations every 20 ms, in one message.
  }
}

// ---- publish thread ----------------------------------------------------------------------------

void LayerMonitor::PublishLoop() {
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(publish_mu_);
      publish_cv_.wait_for(lock, std::chrono::milliseconds(20));
    }
    const bool stopping = stop_.load();
    // The observations since the last pass (best effort), in one message: a JSON array, oldest first
    // (one put per frame was a GIL round trip per frame here and a message per frame to decode in every
    // subscriber, issue 15).
    std::uint64_t head = obs_head_.load(std::memory_order_relaxed);
    const std::uint64_t tail = obs_tail_.load(std::memory_order_acquire);
    nlohmann::json batch = nlohmann::json::array();
    for (; head < tail; ++head) {
      const Observation& o = obs_ring_[head % obs_ring_.size()];
      nlohmann::json j = {
          {"t", o.t}, {"frame", o.frame}, {"layer", o.layer}, {"status", static_cast<int>(o.status)}};
      if (o.status != ObservationStatus::kNoFlame) {
        j["u"] = o.u;
        j["v"] = o.v;
        j["area"] = o.area;
      }
      if (o.status == ObservationStatus::kHeight || o.status == ObservationStatus::kPoorHeight) {
        j["height_mm"] = o.height;
        j["quality_mm"] = o.quality;
        j["segment"] = o.segment;
      }
      batch.push_back(std::move(j));
    }
    obs_head_.store(head, std::memory_order_release);
    if (observation_pub_ && !batch.empty()) observation_pub_->Put(batch.dump());
    // Finished layers (reliable).
    if (ActiveLayer* done = finished_.exchange(nullptr, std::memory_order_acq_rel)) {
      std::unique_ptr<ActiveLayer> layer(done);
      AggregateSummary summary;
      const std::vector<SegmentHeight> result = layer->aggregator.Finish(&summary);
      nlohmann::json h = nlohmann::json::array(), count = nlohmann::json::array(),
                     spread = nlohmann::json::array(), missing = nlohmann::json::array(),
                     rejected = nlohmann::json::array(), poor = nlohmann::json::array();
      int n_missing = 0;
      for (const auto& s : result) {
        h.push_back(NumberOrNull(s.height));
        count.push_back(s.count);
        spread.push_back(NumberOrNull(s.spread));
        missing.push_back(s.missing);
        rejected.push_back(s.rejected);
        poor.push_back(s.poor);
        n_missing += s.missing ? 1 : 0;
      }
      nlohmann::json msg = {{"layer", layer->layer},  {"job", layer->job},          {"segments", result.size()},
                            {"height_mm", h},         {"count", count},             {"spread_mm", spread},
                            {"missing", missing},     {"missing_segments", n_missing}, {"rejected", rejected},
                            {"poor", poor},           {"frames", layer->frames},    {"observations", layer->observations},
                            {"quality_median_mm", NumberOrNull(summary.quality_median_mm)},
                            {"quality_gate_mm", summary.quality_gate_mm}};
      {
        std::lock_guard<std::mutex> lock(heights_mu_);
        heights_[layer->layer] = msg;
        while (static_cast<int>(heights_.size()) > options_.keep_layers) heights_.erase(heights_.begin());
      }
      layers_finished_.fetch_add(1);
      bus_.Put(keys_.LayerHeights(layer->layer), msg.dump(), Delivery::kReliable);
      std::ostringstream gate;  // said only when the steady miss has moved the gate up
      if (summary.quality_gate_mm > layer->aggregator.options().max_quality) {
        gate << std::fixed << std::setprecision(2) << "; quality gate " << summary.quality_gate_mm
             << " mm: the rays miss the torch axis by " << summary.quality_median_mm
             << " mm median (hand-eye calibration?)";
      }
      Log(LogLevel::kInfo, "layer ", layer->layer, ": heights published (", layer->observations, " observations in ",
          layer->frames, " frames, ", n_missing, " of ", result.size(), " segments missing", gate.str(), ")");
    }
    if (stopping) return;
  }
}

nlohmann::json LayerMonitor::Stats() const {
  static const char* kNames[kStages] = {"queue_wait", "tracking", "height", "total"};
  nlohmann::json lat;
  for (int s = 0; s < kStages; ++s) {
    const std::uint64_t n = std::min<std::uint64_t>(latency_count_[s].load(), kLatencyRing);
    std::vector<float> v(n);
    for (std::uint64_t i = 0; i < n; ++i) v[i] = latency_[s * kLatencyRing + static_cast<int>(i)].load();
    lat[kNames[s]] = {{"p50_us", Percentile(v, 0.5) * 1e6},
                      {"p90_us", Percentile(v, 0.9) * 1e6},
                      {"p99_us", Percentile(v, 0.99) * 1e6},
                      {"samples", n}};
  }
  return {{"frames_in", queue_.pushed() + queue_.dropped()},
          {"frames_processed", frames_processed_.load()},
          {"frames_dropped", queue_.dropped()},
          {"frames_waited_for_room", queue_.waited()},
          {"detections", detections_.load()},
          {"heights", heights_ok_.load()},
          {"no_segment", no_segment_.load()},
          {"no_joint_state", no_joints_.load()},
          {"frames_between_layers", frames_between_layers_.load()},
          {"idle_intensity_counts", NumberOrNull(idle_intensity_.load())},
          {"idle_intensity_t_s", idle_intensity_t_.load()},
          {"idle_intensity_frames", idle_frames_.load()},
          {"last_frame", {{"width", last_width_.load()}, {"height", last_height_.load()},
                          {"depth_bits", last_depth_bits_.load()}, {"t_s", last_frame_t_.load()},
                          {"arrival_s", last_frame_arrival_.load()}}},
          {"last_state_t_s", last_state_t_.load()},
          {"clock", options_.clock == FusionClock::kController ? "controller" : "host"},
          {"frames_wrong_depth", frames_wrong_depth_.load()},
          {"frames_waited_for_joints", frames_waited_.load()},
          {"observations_dropped", observations_dropped_.load()},
          {"layers_finished", layers_finished_.load()},
          {"joint_states", joints_.pushed()},
          {"latency", lat}};
}

}  // namespace arcloop::daemon
