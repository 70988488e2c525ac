#include "arcloop/daemon/daemon.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>

#include "arcloop/camera/frame_message.h"
#include "arcloop/daemon/genicam_source.h"
#include "arcloop/daemon/message_limits.h"
#include "arcloop/daemon/steady_clock.h"
#include "arcloop/util/log.h"
#include "arcloop/util/throw.h"
#include "arcloop/util/version.h"

namespace arcloop::daemon {

Daemon::Daemon(Bus& bus, CellConfig config)
    : bus_(bus), config_(std::move(config)), keys_(config_.cell), started_(std::chrono::steady_clock::now()) {
  robot_state_pub_ = bus_.DeclarePublisher(keys_.RobotState(), Delivery::kBestEffort);
  stats_pub_ = bus_.DeclarePublisher(keys_.DaemonStats(), Delivery::kBestEffort);
  StartMeasurement();
  StartStateSource();
  telemetry_ = std::thread([this] { TelemetryLoop(); });
  declarations_.push_back(bus_.DeclareQueryable(keys_.DaemonStatus(), [this](const Query&) {
    return QueryAnswer{Status().dump()};
  }));
  declarations_.push_back(bus_.DeclareQueryable(keys_.DaemonLayer(), [this](const Query& q) {
    layer_queries_.fetch_add(1, std::memory_order_relaxed);
    CheckQueryBytes(q.payload, "layer");
    nlohmann::json spec;
    try {
      spec = nlohmann::json::parse(q.payload);
    } catch (const nlohmann::json::exception& e) {
      throw InvalidArgument(std::string("layer: not JSON: ") + e.what());
    }
    // The camera at its full rate before the layer is armed: its frames are the layer's measurement.
    std::lock_guard<std::mutex> rate_lock(camera_rate_mu_);
    SetCameraRateLocked(camera_fps_, false);
    return QueryAnswer{monitor_->BeginLayer(spec).dump()};
  }));
  declarations_.push_back(bus_.DeclareQueryable(keys_.SpeedPlan(), [this](const Query& q) {
    speed_queries_.fetch_add(1, std::memory_order_relaxed);
    CheckQueryBytes(q.payload, "speed request");
    nlohmann::json request;
    try {
      request = nlohmann::json::parse(q.payload);
    } catch (const nlohmann::json::exception& e) {
      throw InvalidArgument(std::string("speed request: not JSON: ") + e.what());
    }
    return QueryAnswer{speed_service_.Solve(request).dump()};
  }));
  // The token last: once it is visible, every service above answers.
  declarations_.push_back(bus_.DeclareLivelinessToken(keys_.DaemonAlive()));
}

Daemon::~Daemon() { Stop(); }

void Daemon::StartStateSource() {
  const auto& controller = config_.raw.at("controller");
  const std::string protocol = controller.value("protocol", std::string("ethernet"));
  if (protocol != "hses") {
    state_receiver_ = std::make_unique<StateReceiver>(
        controller.at("state_host").get<std::string>(), controller.at("state_port").get<int>(),
        [this](double t, const Dx200State& s) { OnState(t, s); }, controller.at("host").get<std::string>());
    Log(LogLevel::kInfo, "reading the DX200 state stream on udp ", controller.at("state_host").get<std::string>(),
        ":", state_receiver_->port());
    return;
  }
  HsesPollerOptions o = DefaultHsesPollerOptions();
  o.host = controller.at("host").get<std::string>();
  o.port = controller.at("hses_port").get<int>();
  o.rate_hz = controller.at("state_poll_hz").get<double>();
  const auto copy = [](const Eigen::VectorXd& from, auto* to) {
    if (from.size() == static_cast<Eigen::Index>(to->size()))
      for (std::size_t i = 0; i < to->size(); ++i) (*to)[i] = from[static_cast<Eigen::Index>(i)];
  };
  copy(pulses_per_degree_[static_cast<int>(Machine::kMA2010)], &o.robot1_pulses_per_degree);
  copy(pulses_per_degree_[static_cast<int>(Machine::kMA1440)], &o.robot2_pulses_per_degree);
  copy(pulses_per_degree_[static_cast<int>(Machine::kD500B)], &o.station_pulses_per_degree);
  hses_poller_ = std::make_unique<HsesStatePoller>(o, [this](double t, const Dx200State& s) { OnState(t, s); });
  Log(LogLevel::kInfo, "polling the DX200 state over HSES udp ", o.host, ":", o.port, " at ", o.rate_hz,
      " Hz (RB1, RB2, ST1 pulses, status, job line; host-clock time stamps)");
}

void Daemon::WatchHses() {
  if (!hses_poller_) return;
  const double now = SteadySeconds();
  const double last = hses_poller_->last_answer_t();
  const double since_start =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  // A stall: no complete set for 10 poll periods (at least 0.25 s), or none in the first second.
  const double limit = std::max(0.25, 10.0 / hses_poller_->options().rate_hz);
  const bool stalled = last > 0 ? now - last > limit : since_start > std::max(1.0, limit);
  if (stalled && !hses_stalled_) {
    hses_stall_since_ = last > 0 ? last : now - since_start;
    const std::string device = "HSES " + hses_poller_->options().host + ":" +
                               std::to_string(hses_poller_->options().port);
    std::string err = hses_poller_->LastError();
    if (err.rfind(device + ": ", 0) == 0) err = err.substr(device.size() + 2);
    Log(LogLevel::kWarning, device, ": no joint states for ", std::round((now - hses_stall_since_) * 10) / 10,
        " s (", hses_poller_->timeouts(), " timeouts, ", hses_poller_->bad(), " bad answers",
        err.empty() ? "" : "; last: ", err, ")");
  } else if (!stalled && hses_stalled_) {
    Log(LogLevel::kInfo, "HSES ", hses_poller_->options().host, ":", hses_poller_->options().port,
        ": joint states again after a ", std::round((last - hses_stall_since_) * 1000) / 1000, " s gap");
  }
  hses_stalled_ = stalled;
}

namespace {
// How long (wall s) a twin frame waits for room in the frame queue before it is dropped: a frame loop
// stalled longer than this is a daemon in trouble, and the drop is counted as before.
constexpr double kTwinFrameWaitS = 1.0;

// What cell check and an operator need of the GigE Vision camera: which device, what it streams, gaps.
nlohmann::json GenicamStatus(const GenicamSource& g) {
  const GenicamStats st = g.stats();
  return {{"device", g.device()},       {"connected", g.connected()},     {"info", g.info()},
          {"last_error", g.last_error()}, {"gaps", st.gaps},              {"reconnects", st.reconnects},
          {"failed_opens", st.failed_opens}, {"gap_s", st.gap_s},         {"incomplete", st.incomplete},
          {"wrong_format", st.wrong_format}, {"bad_image", st.bad_image}, {"missed", st.missed},
          {"clock_offset_s", st.clock_offset_s}};
}
}  // namespace

nlohmann::json Daemon::Status() const {
  const double uptime = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  return {{"name", "arcloopd"},
          {"version", Version()},
          {"cell", config_.cell},
          {"pid", static_cast<long>(::getpid())},
          {"uptime_s", uptime},
          {"config", config_.source},
          {"config_digest", config_.digest},
          {"state_source", hses_poller_ ? "hses" : "udp"},
          {"state_port", state_port()},
          {"state_packets", state_receiver_ ? state_receiver_->packets() : 0},
          {"state_bad_packets", state_receiver_ ? state_receiver_->bad_packets() : 0},
          {"state_foreign_packets", state_receiver_ ? state_receiver_->foreign_packets() : 0},
          {"hses", hses_poller_ ? hses_poller_->StatusJson() : nlohmann::json()},
          {"speed_plans", speed_service_.solved()},
          {"speed_queries", speed_queries_.load()},
          {"layer_queries", layer_queries_.load()},
          {"bad_frames", bad_frames_.load()},
          {"frames_out_of_order", frames_out_of_order_.load()},
          {"camera_source", camera_source_ ? nlohmann::json{{"frames", camera_source_->frames()},
                                                            {"errors", camera_source_->errors()},
                                                            {"gaps", camera_source_->gaps()}}
                                           : nlohmann::json()},
          {"genicam", genicam_ ? GenicamStatus(*genicam_) : nlohmann::json()},
          {"measurement", monitor_ ? monitor_->Stats() : nlohmann::json()},
          {"previews", previews_.load()},
          {"camera_rate", camera_control_pub_ ? nlohmann::json{{"fps", camera_fps_},
                                                               {"idle_fps", camera_idle_fps_},
                                                               {"changes", camera_rate_changes_.load()}}
                                              : nlohmann::json()}};
}

void Daemon::StartMeasurement() {
  const auto& cam = config_.raw.at("camera");
  const auto& he_r = cam.at("hand_eye_rotation");
  const auto& he_p = cam.at("hand_eye_translation_mm");
  Eigen::Isometry3d X_FC = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) X_FC.linear()(r, c) = he_r[r][c].get<double>();
    X_FC.translation()[r] = he_p[r].get<double>();
  }
  const auto& dist = cam.at("distortion");
  const CameraModel camera(
      CameraIntrinsics{cam.at("fx").get<double>(), cam.at("fy").get<double>(), cam.at("cx").get<double>(),
                       cam.at("cy").get<double>()},
      CameraDistortion{dist[0].get<double>(), dist[1].get<double>(), dist[2].get<double>(), dist[3].get<double>(),
                       dist[4].get<double>()},
      cam.at("width").get<int>(), cam.at("height").get<int>(), X_FC);
  const std::string urdf = config_.raw.at("_urdf").get<std::string>();
  const CellModel cell = CellModel::FromUrdfFile(urdf);
  for (Machine m : {Machine::kMA2010, Machine::kMA1440, Machine::kD500B})
    if (cell.has(m)) pulses_per_degree_[static_cast<int>(m)] = cell.pulses_per_degree(m);
  const auto& src = cam.at("source");
  const std::string kind = src.at("kind").get<std::string>();
  LayerMonitorOptions options;
  // The twin stamps frames and state packets with its simulated controller clock. HSES carries no
  // controller clock: the poller stamps states with the host clock, as on a real cell, so the frames
  // must be host-stamped too.
  const bool hses = config_.raw.at("controller").value("protocol", std::string("ethernet")) == "hses";
  ARCLOOP_THROW_UNLESS(!(hses && kind == "twin"), config_.source,
                       ": controller.protocol hses stamps joint states with the host clock, but camera.source.kind "
                       "twin stamps frames with the twin's controller clock: use a host-stamped camera source "
                       "(genicam, device, gstreamer, files) or controller.protocol ethernet");
  options.clock = kind == "twin" ? FusionClock::kController : FusionClock::kHost;
  camera_fps_ = src.value("fps", 30.0);
  camera_idle_fps_ = src.value("idle_fps", 0.0);
  // Only a camera on the bus follows the rate asked here (the config schema refuses idle_fps for the
  // other sources).
  if (kind == "twin" && camera_idle_fps_ > 0)
    camera_control_pub_ = bus_.DeclarePublisher(keys_.CameraControl(), Delivery::kReliable);
  options.rotation_deg = src.at("rotation_deg").get<int>();
  options.bit_depth = src.at("bit_depth").get<int>();
  options.timestamp_offset_s = src.at("timestamp_offset_s").get<double>();
  // A segment at 17 mm/s lasts ~0.18 s: 5 or 6 frames at 30 fps; 3 kept readings make a height.
  options.aggregation.min_count = 3;
  monitor_ = std::make_unique<LayerMonitor>(bus_, keys_, cell, camera, options);
  if (kind == "twin") {
    const int width = cam.at("width").get<int>(), height = cam.at("height").get<int>();
    // The live view and the recording keep a few frames: they read these previews, so the router does
    // not hand the supervisor every 153.6 kB frame (issue 15: docs/benchmarks.md, 100x real time).
    preview_every_ = config_.raw.at("live").value("preview_every", 0);
    if (preview_every_ > 0) preview_pub_ = bus_.DeclarePublisher(keys_.CameraPreview(), Delivery::kBestEffort);
    // One subscriber callback at a time (the bus's receive thread): the last index and time need no lock.
    frame_subscription_ = bus_.Subscribe(keys_.CameraFrame(), [this, width, height](const Sample& s) {
      FrameHeader h;
      cv::Mat pixels;
      if (DecodeFrameMessage(s.payload, &h, &pixels) != FrameDecodeStatus::kOk || h.width != width ||
          h.height != height) {  // not a frame of this cell's camera
        bad_frames_.fetch_add(1, std::memory_order_relaxed);
        return;
      }
      // A camera counts every frame and its clock does not run back: an index that does not grow, or a
      // time before the last frame's, is a replayed or stale frame, never measured.
      if (last_frame_index_ >= 0 && (static_cast<std::int64_t>(h.frame_index) <= last_frame_index_ ||
                                     h.timestamp_ns < last_frame_ns_)) {
        frames_out_of_order_.fetch_add(1, std::memory_order_relaxed);
        return;
      }
      last_frame_index_ = static_cast<std::int64_t>(h.frame_index);
      last_frame_ns_ = h.timestamp_ns;
      // The twin's frames can wait (its clock stands still while its publication blocks): a full queue
      // waits for the frame loop, up to kTwinFrameWaitS, instead of dropping a frame a cell's camera, at
      // its real rate, would never have overrun the daemon with.
      monitor_->queue().Push(pixels, h.timestamp_ns * 1e-9, static_cast<std::int64_t>(h.frame_index),
                             kTwinFrameWaitS);
      if (preview_pub_ && preview_count_++ % preview_every_ == 0 && preview_pub_->Put(s.payload))
        previews_.fetch_add(1, std::memory_order_relaxed);
    });
  } else if (kind == "files") {
    camera_source_ = OpenFolderSource(src.at("uri").get<std::string>(), src.at("fps").get<double>(), true,
                                      monitor_->queue());
  } else if (kind == "genicam") {
    // A GigE Vision camera through Aravis: frames stamped with the camera's clock mapped to the host's.
    const GenicamSourceOptions genicam = GenicamSourceOptions::FromConfig(src);
    const int depth = genicam.pixel_format == "Mono8" ? 8 : 16;
    ARCLOOP_THROW_UNLESS(depth == options.bit_depth, config_.source, ": camera.source.pixel_format ",
                         genicam.pixel_format, " gives ", depth, "-bit frames but camera.source.bit_depth is ",
                         options.bit_depth, ": every frame would be skipped");
    std::unique_ptr<GenicamSource> source = OpenGenicamSource(genicam, monitor_->queue());
    genicam_ = source.get();
    camera_source_ = std::move(source);
  } else {
    camera_source_ = OpenVideoCaptureSource(src.at("uri").get<std::string>(), monitor_->queue());
  }
  Log(LogLevel::kInfo, "camera source: ", kind, kind == "twin" ? " (" + keys_.CameraFrame() + ")" : "",
      "; cell model ", urdf);
}

void Daemon::OnState(double t_host_s, const Dx200State& state) {
  if (monitor_) monitor_->OnState(t_host_s, state);
  std::unique_lock<std::mutex> lock(latest_mu_, std::try_to_lock);
  if (!lock.owns_lock()) return;
  latest_ = state;
  latest_t_ = t_host_s;
  ++latest_seq_;
}

namespace {
nlohmann::json ToJson(const Eigen::VectorXd& v) {
  nlohmann::json out = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) out.push_back(v[i]);
  return out;
}
}  // namespace

void Daemon::TelemetryLoop() {
  long published_seq = 0;
  auto next_stats = std::chrono::steady_clock::now();
  while (!stopping_) {
    Dx200State s;
    double t = 0;
    long seq;
    {
      std::lock_guard<std::mutex> lock(latest_mu_);
      s = latest_;
      t = latest_t_;
      seq = latest_seq_;
    }
    if (seq != published_seq) {
      published_seq = seq;
      const nlohmann::json msg = {{"t_host_s", t},
                                  {"clock", s.clock},
                                  {"job_line", s.job_line},
                                  {"job_step", s.job_step},
                                  {"flags", s.flags},
                                  {"running", s.running()},
                                  {"servo_on", s.servo_on()},
                                  {"robot1_rad", ToJson(s.Robot1Rad())},
                                  {"robot2_rad", ToJson(s.Robot2Rad())},
                                  {"station_rad", ToJson(s.StationRad())}};
      robot_state_pub_->Put(msg.dump());
    }
    WatchHses();
    const bool each_second = std::chrono::steady_clock::now() >= next_stats;
    WatchCameraRate(each_second);
    if (each_second) {
      next_stats += std::chrono::seconds(1);
      stats_pub_->Put(Status().dump());
    }
    std::unique_lock<std::mutex> lock(stop_mu_);
    stop_cv_.wait_for(lock, std::chrono::milliseconds(20), [this] { return stopping_.load(); });
  }
}

void Daemon::SetCameraRateLocked(double fps, bool republish) {
  if (!camera_control_pub_ || (fps == camera_rate_now_ && !republish)) return;
  if (fps != camera_rate_now_) camera_rate_changes_.fetch_add(1, std::memory_order_relaxed);
  camera_rate_now_ = fps;
  camera_control_pub_->Put(nlohmann::json{{"fps", fps}}.dump());
}

void Daemon::WatchCameraRate(bool republish) {
  if (!camera_control_pub_ || !monitor_) return;
  std::unique_lock<std::mutex> lock(camera_rate_mu_, std::try_to_lock);
  if (!lock.owns_lock()) return;  // a layer is being armed: it sets the rate
  SetCameraRateLocked(monitor_->armed() ? camera_fps_ : camera_idle_fps_, republish);
}

void Daemon::Stop() {
  {
    std::lock_guard<std::mutex> lock(stop_mu_);
    if (stopping_) return;  // the destructor after an explicit Stop()
    stopping_ = true;
  }
  stop_cv_.notify_all();
  if (telemetry_.joinable()) telemetry_.join();
  if (state_receiver_) state_receiver_->Stop();
  if (hses_poller_) hses_poller_->Stop();
  if (frame_subscription_) frame_subscription_->Undeclare();
  if (camera_source_) camera_source_->Stop();
  if (genicam_) Log(LogLevel::kInfo, "camera ", genicam_->device(), " at stop: ", GenicamStatus(*genicam_).dump());
  if (monitor_) {
    monitor_->Stop();
    Log(LogLevel::kInfo, "measurement at stop: ", monitor_->Stats().dump());
  }
  // Token first, so peers see the daemon go before its services stop answering.
  for (auto it = declarations_.rbegin(); it != declarations_.rend(); ++it) (*it)->Undeclare();
  declarations_.clear();
  if (robot_state_pub_) robot_state_pub_->Undeclare();
  if (camera_control_pub_) camera_control_pub_->Undeclare();
  if (preview_pub_) preview_pub_->Undeclare();
  if (stats_pub_) stats_pub_->Undeclare();
}

}  // namespace arcloop::daemon
