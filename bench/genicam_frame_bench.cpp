// Daemon CPU per frame on the GenICam path, from the frame's arrival to its height, at 320x240
// Mono16 (the A320), beside the same measurement path fed from memory (the baseline), in one run.
//
//   GenICam: a GigE Vision camera on 127.0.0.1 (Aravis's ArvGvFakeCamera in a child process,
//            its frames rendered flames) -> GenicamSource (Aravis stream thread + acquisition
//            thread: packets -> buffer -> checks -> time mapping -> FrameQueue); three stream
//            set-ups: the default UDP socket with 1400 B packets, jumbo 8192 B packets, Aravis's
//            packet socket (see genicam_source.h)
//            -> LayerMonitor frame thread (FlameTracker -> HeightEstimator -> segment aggregator).
//   memory:  a thread pushes the same frames into the same LayerMonitor's FrameQueue.
// Both with a 250 Hz state stream of the cell holding the torch over a known flame point
// (support/cell_scene.h), a layer armed, observation publishing off (it comes after the height).
// CPU is read per thread (/proc/self/task/<tid>/schedstat, ns on CPU) over a window of N frames
// after a warm-up; the background (state feeder, idle frame loop) measured with no frames is
// subtracted. The camera's own CPU (the child process) is not the daemon's and is not counted.
//
//   genicam_frame_bench [--frames N] [--fps F]     (defaults: 600 frames at 30 fps)
// Takes the GVCP lock /tmp/arcloop-gvcp-127.0.0.1.lock (port 3956 is fixed by the protocol).
#include <arv.h>
#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/prctl.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "../cpp/tests/support/cell_scene.h"
#include "../cpp/tests/support/fake_bus.h"
#include "../cpp/tests/support/render.h"
#include "arcloop/daemon/genicam_source.h"
#include "arcloop/daemon/layer_monitor.h"
#include "arcloop/daemon/steady_clock.h"
#include "arcloop/flame/flame_tracker.h"

namespace {

using namespace arcloop;
using namespace arcloop::daemon;

constexpr int kW = 320, kH = 240, kDistinctFrames = 32;
constexpr const char* kLockFile = "/tmp/arcloop-gvcp-127.0.0.1.lock";

// ---- the camera (child process) ---------------------------------------------------------

std::vector<cv::Mat>* g_frames = nullptr;
std::atomic<unsigned> g_next{0};

void FillFromFrames(ArvBuffer* buffer, void*, guint32, guint32, ArvPixelFormat format) {
  if (format != ARV_PIXEL_FORMAT_MONO_16 || arv_buffer_get_image_width(buffer) != kW ||
      arv_buffer_get_image_height(buffer) != kH)
    return;
  size_t size = 0;
  void* data = const_cast<void*>(arv_buffer_get_image_data(buffer, &size));
  const cv::Mat& f = (*g_frames)[g_next.fetch_add(1) % g_frames->size()];
  std::memcpy(data, f.data, f.total() * f.elemSize());  // fill_buffer checked the allocation >= payload
}

[[noreturn]] void RunCamera(int ready_fd) {
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);
  ArvGvFakeCamera* camera = arv_gv_fake_camera_new("127.0.0.1", "BENCH01");
  const bool ok = camera != nullptr && arv_gv_fake_camera_is_running(camera);
  if (ok) arv_fake_camera_set_fill_pattern(arv_gv_fake_camera_get_fake_camera(camera), FillFromFrames, nullptr);
  const char c = ok ? 'y' : 'n';
  if (::write(ready_fd, &c, 1) != 1) ::_exit(2);
  if (ok) {
    int sig = 0;
    sigwait(&stop, &sig);
  }
  if (camera != nullptr) g_object_unref(camera);
  ::_exit(ok ? 0 : 1);
}

// ---- per-thread CPU ----------------------------------------------------------------------

struct ThreadCpu {
  std::string name;
  double cpu_s{0};
};

std::map<int, ThreadCpu> SnapshotThreads() {
  std::map<int, ThreadCpu> out;
  DIR* d = opendir("/proc/self/task");
  if (d == nullptr) return out;
  while (dirent* e = readdir(d)) {
    if (e->d_name[0] == '.') continue;
    const std::string base = std::string("/proc/self/task/") + e->d_name;
    ThreadCpu t;
    std::ifstream(base + "/comm") >> t.name;
    unsigned long long ns = 0;
    std::ifstream(base + "/schedstat") >> ns;
    t.cpu_s = static_cast<double>(ns) * 1e-9;
    out[std::atoi(e->d_name)] = t;
  }
  closedir(d);
  return out;
}

// CPU (s) per group of threads between two snapshots. Groups: "aravis" (Aravis's threads),
// "source" (the acquisition thread), "states" and "memory" (this benchmark's feeders), "main",
// "monitor" (every other thread: the LayerMonitor frame and publish threads).
std::map<std::string, double> CpuByGroup(const std::map<int, ThreadCpu>& a, const std::map<int, ThreadCpu>& b) {
  std::map<std::string, double> out;
  const int main_tid = static_cast<int>(::getpid());
  for (const auto& [tid, t] : b) {
    const auto it = a.find(tid);
    const double d = t.cpu_s - (it != a.end() ? it->second.cpu_s : 0.0);
    std::string g = "monitor";
    if (tid == main_tid) g = "main";
    else if (t.name.rfind("arv", 0) == 0) g = "aravis";
    else if (t.name == "arcloop-gige") g = "source";
    else if (t.name == "bench-states") g = "states";
    else if (t.name == "bench-memory") g = "memory";
    out[g] += d;
  }
  return out;
}

// ---- the measured path -----------------------------------------------------------------

Dx200State StateAt(const CellJoints& q, bool running, int line) {
  Dx200State s;
  s.flags = kDx200ServoOn | (running ? std::uint32_t{kDx200Running} : 0u);
  s.job_line = line;
  auto deg_e4 = [](double rad) { return static_cast<std::int32_t>(std::lround(rad * 180.0 / M_PI * 1e4)); };
  for (int j = 0; j < 6; ++j) {
    s.robot1_deg_e4[j] = deg_e4(q[j]);
    s.robot2_deg_e4[j] = deg_e4(q[6 + j]);
  }
  for (int j = 0; j < 2; ++j) s.station_deg_e4[j] = deg_e4(q[12 + j]);
  return s;
}

std::string LayerPayload(const arcloop::testing::CellScene& scene) {
  nlohmann::json X_SP = nlohmann::json::array();
  for (int r = 0; r < 4; ++r)
    X_SP.push_back({r == 0 ? 1.0 : 0.0, r == 1 ? 1.0 : 0.0, r == 2 ? 1.0 : 0.0, r == 3 ? 1.0 : 0.0});
  const Eigen::Vector3d& p = scene.layer.p_PR_P;
  return nlohmann::json{{"layer", 1},
                        {"job", "L001"},
                        {"segment_lines", nlohmann::json::array({nlohmann::json::array({"L001", 10})})},
                        {"axis_point_mm", {p.x(), p.y(), p.z()}},
                        {"axis_dir", {0.0, 1.0, 0.0}},
                        {"layer_angle_rad", scene.layer.angle},
                        {"base_thickness_mm", 4.0},
                        {"X_SP", X_SP}}
      .dump();
}

struct Window {
  long frames{0};
  double wall_s{0};
  std::map<std::string, double> cpu;  // s per thread group
};

// Waits for `warmup` processed frames, then measures over the next `n`.
Window Measure(LayerMonitor& monitor, long warmup, long n, double timeout_s) {
  auto processed = [&] { return monitor.Stats().at("frames_processed").get<long>(); };
  const double deadline = SteadySeconds() + timeout_s;
  const long start = processed() + warmup;
  while (processed() < start && SteadySeconds() < deadline) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const long f0 = processed();
  const auto a = SnapshotThreads();
  const double t0 = SteadySeconds();
  while (processed() < f0 + n && SteadySeconds() < deadline) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const auto b = SnapshotThreads();
  Window w;
  w.frames = processed() - f0;
  w.wall_s = SteadySeconds() - t0;
  w.cpu = CpuByGroup(a, b);
  return w;
}

double Get(const std::map<std::string, double>& m, const char* k) {
  const auto it = m.find(k);
  return it == m.end() ? 0.0 : it->second;
}

}  // namespace

int main(int argc, char** argv) {
  long n = 600;
  double fps = 30.0;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::string(argv[i]) == "--frames") n = std::stol(argv[i + 1]);
    else if (std::string(argv[i]) == "--fps") fps = std::stod(argv[i + 1]);
  }

  // The flame frames, rendered before any thread exists (the camera child is forked next).
  arcloop::testing::CellScene scene;
  Eigen::Vector2d uv;
  if (!arcloop::testing::A320().ProjectOpenCV(scene.X_WC, scene.p_WM(), &uv)) {
    std::fprintf(stderr, "the scene's flame point is not in view\n");
    return 1;
  }
  std::vector<cv::Mat> frames;
  for (int k = 0; k < kDistinctFrames; ++k) {
    arcloop::testing::FlameScene flame;
    flame.u = uv.x() + 0.3 * std::sin(k * 0.7);
    flame.v = uv.y() + 0.3 * std::cos(k * 0.5);
    flame.peak = 50000;
    flame.noise_sigma = 120;
    flame.seed = static_cast<std::uint64_t>(k + 1);
    frames.push_back(arcloop::testing::Render(flame));
  }
  g_frames = &frames;

  const int lock = ::open(kLockFile, O_RDWR | O_CREAT | O_CLOEXEC, 0666);
  if (lock < 0 || ::flock(lock, LOCK_EX) != 0) {
    std::fprintf(stderr, "cannot lock %s\n", kLockFile);
    return 1;
  }
  int ready[2];
  if (::pipe(ready) != 0) return 1;
  const pid_t camera = ::fork();
  if (camera == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);  // never outlive the benchmark
    ::close(lock);                       // nor hold its lock
    ::close(ready[0]);
    RunCamera(ready[1]);
  }
  ::close(ready[1]);
  char c = 0;
  if (::read(ready[0], &c, 1) != 1 || c != 'y') {
    std::fprintf(stderr, "the fake GigE Vision camera did not start on 127.0.0.1:3956 (port in use?)\n");
    ::kill(camera, SIGKILL);
    ::waitpid(camera, nullptr, 0);
    return 1;
  }
  auto stop_camera = [&] {
    ::kill(camera, SIGTERM);
    ::waitpid(camera, nullptr, 0);
  };

  arcloop::testing::FakeBus bus;
  Keys keys("bench");
  LayerMonitorOptions options;
  options.clock = FusionClock::kHost;  // a real camera: host-stamped states, camera time mapped to host
  options.publish_observations = false;
  options.aggregation.min_count = 3;
  LayerMonitor monitor(bus, keys, scene.model, arcloop::testing::A320(), options);
  monitor.BeginLayer(nlohmann::json::parse(LayerPayload(scene)));

  std::atomic<bool> stop_states{false};
  std::thread states([&] {
    pthread_setname_np(pthread_self(), "bench-states");
    auto next = std::chrono::steady_clock::now();
    while (!stop_states) {
      // Stamped 10 ms ahead: no frame waits for the joint states (that wait is the fusion's policy,
      // not per-frame work), in both paths alike.
      monitor.OnState(SteadySeconds() + 0.010, StateAt(scene.q, true, 10));
      next += std::chrono::microseconds(4000);
      std::this_thread::sleep_until(next);
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));

  std::fprintf(stderr, "[bench] background (no frames) 2 s\n");
  // Background: the state stream and the idle frame loop, no frames.
  const auto idle_a = SnapshotThreads();
  const double idle_t0 = SteadySeconds();
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const auto idle = CpuByGroup(idle_a, SnapshotThreads());
  const double idle_s = SteadySeconds() - idle_t0;
  const double monitor_idle_per_s = Get(idle, "monitor") / idle_s;

  std::fprintf(stderr, "[bench] memory path: %ld frames at %.0f fps\n", n, fps);
  // Baseline: frames from memory into the FrameQueue at the same rate, stamped on arrival.
  std::atomic<bool> stop_memory{false};
  std::thread memory([&] {
    pthread_setname_np(pthread_self(), "bench-memory");
    auto next = std::chrono::steady_clock::now();
    std::int64_t k = 0;
    while (!stop_memory) {
      monitor.queue().Push(frames[static_cast<size_t>(k) % frames.size()], SteadySeconds(), k);
      ++k;
      next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(1.0 / fps));
      std::this_thread::sleep_until(next);
    }
  });
  const Window mem = Measure(monitor, static_cast<long>(fps), n, 120.0);
  stop_memory = true;
  memory.join();

  // GenICam: the camera on 127.0.0.1 through Aravis, in three stream set-ups.
  struct Setup {
    const char* name;
    bool packet_socket;
    int packet_size;
  };
  // The first is the daemon's default (camera.source.packet_size 0 negotiates 1400 B on this fake camera).
  const std::vector<Setup> setups = {{"UDP socket, 1400 B packets (default)", false, 1400},
                                     {"UDP socket, 8192 B packets (jumbo)", false, 8192},
                                     {"packet socket, 1400 B packets", true, 1400}};
  struct Result {
    Window w;
    GenicamStats stats;
  };
  std::vector<Result> results;
  for (const Setup& setup : setups) {
    std::fprintf(stderr, "[bench] GenICam path (%s): %ld frames at %.0f fps\n", setup.name, n, fps);
    GenicamSourceOptions go;
    go.uri = "127.0.0.1";
    go.pixel_format = "Mono16";
    go.fps = fps;
    go.roi = {0, 0, kW, kH};
    go.packet_socket = setup.packet_socket;
    go.packet_size = setup.packet_size;
    try {
      auto source = OpenGenicamSource(go, monitor.queue());
      const GenicamStats before = source->stats();
      Result r;
      r.w = Measure(monitor, static_cast<long>(fps), n, 120.0);
      r.stats = source->stats();
      r.stats.handover_s -= before.handover_s;
      source->Stop();
      results.push_back(r);
      std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the camera sees its controller go
    } catch (const std::exception& e) {
      std::fprintf(stderr, "GenICam source: %s\n", e.what());
      stop_states = true;
      states.join();
      monitor.Stop();
      stop_camera();
      return 1;
    }
  }
  const nlohmann::json all_stats = monitor.Stats();
  stop_states = true;
  states.join();
  monitor.Stop();
  stop_camera();

  // The tracker back to back on the same frames, one thread, warm caches: what the per-frame work
  // costs without the wake-ups and cache misses of a pipeline at camera rate.
  FlameTracker tracker;
  FlameDetection det;
  std::vector<double> hot;
  for (int k = 0; k < 2000; ++k) {
    const double t0 = SteadySeconds();
    tracker.Detect(frames[static_cast<size_t>(k) % frames.size()], &det);
    hot.push_back(SteadySeconds() - t0);
  }
  std::sort(hot.begin(), hot.end());

  auto per_frame_us = [](double s, long frames) { return frames > 0 ? s / static_cast<double>(frames) * 1e6 : 0.0; };
  // Frame thread CPU per frame: the monitor threads minus their idle polling over the window.
  auto monitor_us = [&](const Window& w) {
    return per_frame_us(Get(w.cpu, "monitor") - monitor_idle_per_s * w.wall_s, w.frames);
  };
  const double mem_feed = per_frame_us(Get(mem.cpu, "memory"), mem.frames);
  const double mem_total = mem_feed + monitor_us(mem);

  std::printf("genicam frame path: %dx%d Mono16 at %.0f fps, %ld frames per path; camera: ArvGvFakeCamera on "
              "127.0.0.1 (a child process, not counted)\n", kW, kH, fps, n);
  std::printf("daemon CPU per frame, arrival -> height (us; the idle background, %.1f%% of a core, subtracted):\n",
              100.0 * (Get(idle, "monitor") + Get(idle, "states")) / idle_s);
  std::printf("  %-50s %7s %10s %8s %13s %9s\n", "path", "total", "transport", "source", "track+height",
              "handover");
  std::printf("  %-50s %7.1f %10s %8.1f %13.1f %9s\n", "baseline: memory -> FrameQueue -> height", mem_total, "-",
              mem_feed, monitor_us(mem), "-");
  double first_total = 0.0;
  for (size_t i = 0; i < results.size(); ++i) {
    const Result& r = results[i];
    const double transport = per_frame_us(Get(r.w.cpu, "aravis"), r.w.frames);
    const double source = per_frame_us(Get(r.w.cpu, "source"), r.w.frames);
    const double total = transport + source + monitor_us(r.w);
    if (i == 0) first_total = total;
    std::printf("  %-50s %7.1f %10.1f %8.1f %13.1f %9.1f   (+%.1f us over the baseline; %ld errors, %ld gaps)\n",
                (std::string("GenICam, ") + setups[i].name).c_str(), total, transport, source, monitor_us(r.w),
                per_frame_us(r.stats.handover_s, r.w.frames), total - mem_total, r.stats.errors, r.stats.gaps);
  }
  std::printf("  columns: transport = Aravis's threads (packets -> buffer), source = the acquisition thread "
              "(CPU), handover = its wall time per frame, buffer popped -> given back\n");
  const auto& lat = all_stats.at("latency");
  std::printf("  LayerMonitor stage medians (all runs): tracking %.1f us, height %.1f us; the tracker back to back "
              "(warm): %.1f us median\n",
              lat.at("tracking").at("p50_us").get<double>(), lat.at("height").at("p50_us").get<double>(),
              hot[hot.size() / 2] * 1e6);
  std::printf("  heights %ld of %ld frames processed\n", all_stats.at("heights").get<long>(),
              all_stats.at("frames_processed").get<long>());
  std::printf("target: GenICam arrival -> height <= 50 us per frame: %s (%.1f us, default set-up)\n",
              first_total <= 50.0 ? "met" : "NOT met", first_total);
  return 0;
}
