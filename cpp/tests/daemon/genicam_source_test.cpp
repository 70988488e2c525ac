// GenicamSource against Aravis's fake GigE Vision camera (arv-fake-gv-camera-0.8, Debian
// aravis-tools) on 127.0.0.1: frame size and depth checked against the fake camera's own pattern
// (a transcription of arv_fake_camera_diagonal_ramp), Mono8 accepted, formats the camera cannot
// stream refused with the device named, camera time mapped onto the host clock (the fake camera
// stamps frames with the host's CLOCK_REALTIME, an independent reference), a cable pull (the camera
// killed, then started again) counted as one gap with frames again after it. CameraClockMapper is
// checked on synthetic clocks with a known offset and drift.
//
// Network: the source opens the camera by address (unicast GVCP to 127.0.0.1:3956 only, no
// discovery); the fake camera is bound to 127.0.0.1. GVCP's port 3956 is fixed by the protocol, so
// concurrent runs take turns on the lock file /tmp/arcloop-gvcp-127.0.0.1.lock (the twin's GV
// camera tests take the same lock).
#include "arcloop/daemon/genicam_source.h"

#include <arv.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "arcloop/daemon/steady_clock.h"
#include "arcloop/util/throw.h"

namespace arcloop::daemon {
namespace {

namespace fs = std::filesystem;

constexpr const char* kLoopback = "127.0.0.1";
constexpr const char* kFakeCamera = "arv-fake-gv-camera-0.8";
constexpr const char* kLockFile = "/tmp/arcloop-gvcp-127.0.0.1.lock";

bool OnPath(const std::string& program) {
  const char* path = std::getenv("PATH");
  std::string p = path != nullptr ? path : "";
  size_t start = 0;
  while (start <= p.size()) {
    const size_t end = std::min(p.find(':', start), p.size());
    if (::access((p.substr(start, end - start) + "/" + program).c_str(), X_OK) == 0) return true;
    start = end + 1;
  }
  return false;
}

// Whether nothing is bound to 127.0.0.1:3956 (UDP) right now.
bool GvcpPortFree() {
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(3956);
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  ::close(fd);
  return ok;
}

// Exclusive use of 127.0.0.1:3956 for one test: the lock, then a port nobody outside it holds.
class GvcpPortLock {
 public:
  GvcpPortLock() {
    fd_ = ::open(kLockFile, O_RDWR | O_CREAT | O_CLOEXEC, 0666);
    if (fd_ < 0) return;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(300);
    while (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      if (std::chrono::steady_clock::now() > deadline) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    locked_ = true;
    for (int i = 0; i < 100 && !GvcpPortFree(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    port_free_ = GvcpPortFree();
  }
  ~GvcpPortLock() {
    if (fd_ >= 0) ::close(fd_);  // releases the lock
  }
  bool ok() const { return locked_ && port_free_; }
  std::string why() const {
    if (!locked_) return std::string("could not take ") + kLockFile + " within 300 s";
    return "127.0.0.1:3956 (GVCP) is held by a process outside " + std::string(kLockFile);
  }

 private:
  int fd_{-1};
  bool locked_{false};
  bool port_free_{false};
};

// Aravis's fake GigE Vision camera on 127.0.0.1, as a child process that dies with the test
// (PR_SET_PDEATHSIG: a crashed test leaves no camera holding the port) and is stopped and reaped
// by Kill() or the destructor.
class FakeGvCamera {
 public:
  // Starts it with `serial` (and a GenICam file, "" = the built-in one); waits until it answers.
  ::testing::AssertionResult Start(const std::string& serial, const std::string& genicam = "") {
    std::vector<std::string> argv = {kFakeCamera, "-i", kLoopback, "-s", serial};
    if (!genicam.empty()) argv.insert(argv.end(), {"-g", genicam});
    pid_ = ::fork();
    if (pid_ < 0) return ::testing::AssertionFailure() << "fork failed";
    if (pid_ == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      const int null = ::open("/dev/null", O_WRONLY);
      if (null >= 0) ::dup2(null, 1);
      sigset_t none;
      sigemptyset(&none);
      ::sigprocmask(SIG_SETMASK, &none, nullptr);
      std::vector<char*> args;
      for (auto& a : argv) args.push_back(a.data());
      args.push_back(nullptr);
      ::execvp(args[0], args.data());
      ::_exit(127);
    }
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < deadline) {
      if (GvcpAnswers(kLoopback, 0.1)) return ::testing::AssertionSuccess();
      if (::waitpid(pid_, nullptr, WNOHANG) == pid_) {
        pid_ = -1;
        return ::testing::AssertionFailure() << kFakeCamera << " exited at start";
      }
    }
    return ::testing::AssertionFailure() << kFakeCamera << " did not answer GVCP on 127.0.0.1:3956 within 10 s";
  }
  // The cable pull: SIGKILL, no goodbye.
  void Kill() { Stop(SIGKILL); }
  ~FakeGvCamera() { Stop(SIGTERM); }

 private:
  void Stop(int sig) {
    if (pid_ <= 0) return;
    ::kill(pid_, sig);
    bool reaped = false;
    for (int i = 0; i < 500 && !reaped; ++i) {
      reaped = ::waitpid(pid_, nullptr, WNOHANG) == pid_;
      if (!reaped) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    if (!reaped) {  // still there after 5 s
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
    pid_ = -1;
  }
  pid_t pid_{-1};
};

// The fake camera's built-in GenICam XML (read from the library, no network), edited by `edit`.
std::string WriteEditedGenicam(const fs::path& dir, const std::string& name,
                               const std::function<void(std::string&)>& edit) {
  ArvFakeCamera* fake = arv_fake_camera_new("XMLDUMP");
  size_t size = 0;
  const char* xml = arv_fake_camera_get_genicam_xml(fake, &size);
  std::string text(xml, size);
  g_object_unref(fake);
  edit(text);
  const fs::path path = dir / name;
  std::ofstream(path) << text;
  return path.string();
}

// Removes the <EnumEntry Name="entry" ...>...</EnumEntry> block of `entry`.
bool RemoveEnumEntry(std::string& xml, const std::string& entry) {
  const size_t start = xml.find("<EnumEntry Name=\"" + entry + "\"");
  if (start == std::string::npos) return false;
  const size_t end = xml.find("</EnumEntry>", start);
  if (end == std::string::npos) return false;
  xml.erase(start, end + std::string("</EnumEntry>").size() - start);
  return true;
}

struct Got {
  cv::Mat image;
  double t_s{0}, arrival_s{0};
  std::int64_t index{0};
};

// Takes up to n frames off the queue within timeout_s (s).
std::vector<Got> Collect(FrameQueue& q, int n, double timeout_s) {
  std::vector<Got> out;
  const double deadline = SteadySeconds() + timeout_s;
  while (static_cast<int>(out.size()) < n && SteadySeconds() < deadline) {
    if (const Frame* f = q.WaitFront(0.1)) {
      out.push_back({f->image.clone(), f->t_s, f->arrival_s, f->index});
      q.Release();
    }
  }
  return out;
}

void Drain(FrameQueue& q) {
  while (q.Front() != nullptr) q.Release();
}

template <typename Pred>
bool WaitUntil(Pred pred, double timeout_s) {
  const double deadline = SteadySeconds() + timeout_s;
  while (SteadySeconds() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return pred();
}

// The fake camera's diagonal ramp (Aravis 0.8 arv_fake_camera_diagonal_ramp, default exposure and
// gain: scale 1): Mono8 (x + y + id) % 255, Mono16 (256 x + 256 y + 256 id) % 65535. With v00 the
// value at (0, 0) the frame's pixels are (v00 + step (x + y)) % modulus. Returns the first pixel
// that differs, or "" if none.
std::string CheckRamp(const cv::Mat& m) {
  const bool wide = m.depth() == CV_16U;
  const long modulus = wide ? 65535 : 255, step = wide ? 256 : 1;
  const long v00 = wide ? m.at<std::uint16_t>(0, 0) : m.at<std::uint8_t>(0, 0);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x) {
      const long want = (v00 + step * (x + y)) % modulus;
      const long got = wide ? m.at<std::uint16_t>(y, x) : m.at<std::uint8_t>(y, x);
      if (got != want)
        return "pixel (" + std::to_string(x) + ", " + std::to_string(y) + ") = " + std::to_string(got) + ", the ramp gives " +
               std::to_string(want);
    }
  return "";
}

// The camera frame id a ramp frame carries, as its offset in ramp steps from another frame's.
long RampAdvance(const cv::Mat& from, const cv::Mat& to) {
  const bool wide = from.depth() == CV_16U;
  const long modulus = wide ? 65535 : 255, step = wide ? 256 : 1;
  const long a = wide ? from.at<std::uint16_t>(0, 0) : from.at<std::uint8_t>(0, 0);
  const long b = wide ? to.at<std::uint16_t>(0, 0) : to.at<std::uint8_t>(0, 0);
  long d = ((b - a) % modulus + modulus) % modulus;
  // d = step * k mod modulus: find k (the frame id advance) by search (k < modulus).
  for (long k = 0; k < modulus; ++k)
    if ((step * k) % modulus == d) return k;
  return -1;
}

double RealtimeMinusSteady() {
  std::vector<double> d;
  for (int i = 0; i < 9; ++i) {
    timespec rt{};
    const double a = SteadySeconds();
    clock_gettime(CLOCK_REALTIME, &rt);
    const double b = SteadySeconds();
    d.push_back(static_cast<double>(rt.tv_sec) + rt.tv_nsec * 1e-9 - 0.5 * (a + b));
  }
  std::sort(d.begin(), d.end());
  return d[d.size() / 2];
}

class GenicamSourceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(OnPath(kFakeCamera)) << kFakeCamera << " is not on PATH (Debian package aravis-tools)";
    ASSERT_TRUE(lock_.ok()) << lock_.why();
    serial_ = "HC" + std::to_string(::getpid() % 100000);
    dir_ = fs::temp_directory_path() / ("arcloop-genicam-" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  GenicamSourceOptions Options(const std::string& format = "Mono16") const {
    GenicamSourceOptions o;
    o.uri = kLoopback;
    o.pixel_format = format;
    o.fps = 30.0;
    o.roi = {16, 8, 320, 240};
    o.timeout_s = 0.5;
    o.reconnect_delay_s = 0.2;
    return o;
  }

  GvcpPortLock lock_;
  std::string serial_;
  fs::path dir_;
  FakeGvCamera camera_;
  FrameQueue queue_{64};
};

TEST_F(GenicamSourceTest, DeliversMono16FramesOfTheRoiFromTheCameraOpenedByAddress) {
  ASSERT_TRUE(camera_.Start(serial_));
  auto source = OpenGenicamSource(Options(), queue_);
  EXPECT_NE(source->device().find(serial_), std::string::npos) << source->device();  // our camera, by its serial
  EXPECT_NE(source->device().find("127.0.0.1"), std::string::npos);
  const nlohmann::json info = source->info();
  EXPECT_EQ(info.at("pixel_format"), "Mono16");
  EXPECT_EQ(info.at("width"), 320);
  EXPECT_EQ(info.at("height"), 240);
  EXPECT_EQ(info.at("offset_x"), 16);
  EXPECT_EQ(info.at("offset_y"), 8);
  EXPECT_NEAR(info.at("fps").get<double>(), 30.0, 0.1);

  const std::vector<Got> got = Collect(queue_, 15, 10.0);
  ASSERT_EQ(got.size(), 15u);
  int consecutive = 0;
  for (size_t k = 0; k < got.size(); ++k) {
    const cv::Mat& m = got[k].image;
    ASSERT_EQ(m.type(), CV_16UC1);
    ASSERT_EQ(m.cols, 320);
    ASSERT_EQ(m.rows, 240);
    EXPECT_EQ(CheckRamp(m), "") << "frame " << k;
    EXPECT_EQ(got[k].index, static_cast<std::int64_t>(k));
    if (k > 0) {
      const long advance = RampAdvance(got[k - 1].image, m);  // camera frame ids only move forward
      EXPECT_GE(advance, 1) << "frame " << k;
      consecutive += advance == 1;
    }
  }
  EXPECT_GE(consecutive, 10);  // on a loaded machine the odd frame may be incomplete, not many
  EXPECT_GE(source->frames(), 15);
  EXPECT_EQ(source->gaps(), 0);
  EXPECT_EQ(source->stats().wrong_format, 0);
  source->Stop();
}

TEST_F(GenicamSourceTest, AcceptsMono8) {
  ASSERT_TRUE(camera_.Start(serial_));
  auto source = OpenGenicamSource(Options("Mono8"), queue_);
  EXPECT_EQ(source->info().at("pixel_format"), "Mono8");
  const std::vector<Got> got = Collect(queue_, 5, 10.0);
  ASSERT_EQ(got.size(), 5u);
  for (const Got& g : got) {
    ASSERT_EQ(g.image.type(), CV_8UC1);
    ASSERT_EQ(g.image.size(), cv::Size(320, 240));
    EXPECT_EQ(CheckRamp(g.image), "");
  }
}

TEST_F(GenicamSourceTest, RefusesAFormatOtherThanMono16OrMono8NamingTheCamera) {
  GenicamSourceOptions o = Options("RGB8");
  try {
    OpenGenicamSource(o, queue_);
    FAIL() << "RGB8 was accepted";
  } catch (const InvalidArgument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("RGB8"), std::string::npos) << what;
    EXPECT_NE(what.find("127.0.0.1"), std::string::npos) << what;
    EXPECT_NE(what.find("camera.source.pixel_format"), std::string::npos) << what;
  }
}

TEST_F(GenicamSourceTest, RefusesACameraWithoutMonoFormatsNamingItAndWhatItOffers) {
  const std::string xml = WriteEditedGenicam(dir_, "colour.xml", [](std::string& x) {
    ASSERT_TRUE(RemoveEnumEntry(x, "Mono8"));
    ASSERT_TRUE(RemoveEnumEntry(x, "Mono16"));
  });
  ASSERT_TRUE(camera_.Start(serial_, xml));
  try {
    OpenGenicamSource(Options(), queue_);
    FAIL() << "a camera without Mono16 was accepted";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(serial_), std::string::npos) << what;  // the device, by its serial
    EXPECT_NE(what.find("PixelFormat Mono16"), std::string::npos) << what;
    EXPECT_NE(what.find("RGB8"), std::string::npos) << what;  // what it offers instead
  }
}

// A camera that reports the format it was given but streams another: its GenICam PixelFormat
// node points at a scratch register, so the sensor keeps its own (Mono8 by default).
TEST_F(GenicamSourceTest, CountsFramesOfAnotherFormatThanTheCameraReportsAndUsesNone) {
  const std::string xml = WriteEditedGenicam(dir_, "liar.xml", [](std::string& x) {
    const std::string from = "<pValue>PixelFormatRegister</pValue>";
    const size_t at = x.find(from);
    ASSERT_NE(at, std::string::npos);
    x.replace(at, from.size(), "<pValue>TestRegister</pValue>");
  });
  ASSERT_TRUE(camera_.Start(serial_, xml));
  auto source = OpenGenicamSource(Options("Mono16"), queue_);
  ASSERT_TRUE(WaitUntil([&] { return source->stats().wrong_format >= 5; }, 10.0))
      << "wrong_format " << source->stats().wrong_format << ", incomplete " << source->stats().incomplete;
  EXPECT_EQ(source->frames(), 0);
  EXPECT_EQ(queue_.pushed(), 0);
  EXPECT_GE(source->errors(), 5);
  const std::string e = source->last_error();
  EXPECT_NE(e.find(serial_), std::string::npos) << e;
  EXPECT_NE(e.find("Mono8"), std::string::npos) << e;
  EXPECT_NE(e.find("Mono16"), std::string::npos) << e;
}

TEST_F(GenicamSourceTest, TimestampsIncreaseAndLieOnTheHostClock) {
  ASSERT_TRUE(camera_.Start(serial_));
  GenicamSourceOptions o = Options();
  o.fps = 25.0;
  auto source = OpenGenicamSource(o, queue_);
  const std::vector<Got> got = Collect(queue_, 40, 15.0);
  ASSERT_EQ(got.size(), 40u);
  const double realtime_minus_steady = RealtimeMinusSteady();
  const double period = 1.0 / 25.0;
  std::vector<double> phase;
  for (size_t k = 0; k < got.size(); ++k) {
    if (k > 0) {
      EXPECT_GT(got[k].t_s, got[k - 1].t_s) << "frame " << k;
    }
    EXPECT_LE(got[k].t_s, got[k].arrival_s) << "frame " << k;           // never after it arrived
    EXPECT_LT(got[k].arrival_s - got[k].t_s, 0.25) << "frame " << k;    // nor long before
    // The fake camera stamps each frame with CLOCK_REALTIME when it fills it, on the multiples of
    // the frame period (arv_fake_camera_get_sleep_time_for_next_frame): on the realtime clock the
    // mapped time sits just after such a multiple (by the camera's wake-up, the loopback transfer).
    if (k >= 10) phase.push_back(std::fmod(got[k].t_s + realtime_minus_steady, period));
  }
  std::sort(phase.begin(), phase.end());
  // Measured on the loaded 2-core machine: median 1-4 ms, 90% <= 4.5 ms (the arrival times: 90% up to
  // 8 ms, max 17 ms). The bounds leave room for load; a time mapped > 12 ms late, or early at all
  // (it wraps to just under 40 ms), fails.
  const std::string quantiles = "phase after the period boundary (s): 10% " + std::to_string(phase[phase.size() / 10]) +
                                ", median " + std::to_string(phase[phase.size() / 2]) + ", 90% " +
                                std::to_string(phase[phase.size() * 9 / 10]) + ", max " + std::to_string(phase.back());
  EXPECT_LT(phase[phase.size() / 2], 0.008) << quantiles;
  EXPECT_LT(phase[phase.size() * 9 / 10], 0.012) << quantiles;
  const double offset = source->stats().clock_offset_s;
  EXPECT_TRUE(std::isfinite(offset));
}

TEST_F(GenicamSourceTest, ACablePullIsOneCountedGapThenFramesAgain) {
  ASSERT_TRUE(camera_.Start(serial_));
  auto source = OpenGenicamSource(Options(), queue_);
  ASSERT_EQ(Collect(queue_, 5, 10.0).size(), 5u);
  const double before_t = SteadySeconds();

  camera_.Kill();
  ASSERT_TRUE(WaitUntil([&] { return source->gaps() >= 1; }, 6.0)) << "no gap counted after the camera vanished";
  const double gap_seen = SteadySeconds();
  EXPECT_LT(gap_seen - before_t, 0.5 + 3.0);  // timeout_s plus the camera's release
  EXPECT_FALSE(source->connected());
  Drain(queue_);
  const long frames_in_gap = source->frames();
  ASSERT_TRUE(WaitUntil([&] { return source->stats().failed_opens >= 2; }, 8.0)) << "no re-open attempts";
  EXPECT_EQ(source->frames(), frames_in_gap);  // frames() stays flat: the pause shows
  EXPECT_NE(source->last_error().find("127.0.0.1"), std::string::npos) << source->last_error();

  ASSERT_TRUE(camera_.Start(serial_));
  ASSERT_TRUE(WaitUntil([&] { return source->frames() > frames_in_gap + 3; }, 15.0))
      << "no frames after the camera came back: " << source->last_error();
  const std::vector<Got> after = Collect(queue_, 3, 5.0);
  ASSERT_EQ(after.size(), 3u);
  for (const Got& g : after) {
    EXPECT_EQ(g.image.type(), CV_16UC1);
    EXPECT_EQ(g.image.size(), cv::Size(320, 240));
    EXPECT_GT(g.t_s, before_t);  // the new connection's clock is on the host clock too
    EXPECT_EQ(CheckRamp(g.image), "");
  }
  const GenicamStats s = source->stats();
  EXPECT_EQ(s.gaps, 1);
  EXPECT_EQ(s.reconnects, 1);
  EXPECT_GE(s.errors, 1);
  EXPECT_GT(s.gap_s, 0.5);
  EXPECT_TRUE(source->connected());
  source->Stop();
}

TEST(GenicamSourceOptions, FromTheCellConfigAndErrorsNamingTheKey) {
  const nlohmann::json src = {{"kind", "genicam"},   {"uri", "192.168.10.20"}, {"pixel_format", "Mono8"},
                              {"roi", {0, 0, 320, 240}}, {"fps", 9.0},        {"packet_size", 1500},
                              {"timeout_s", 2.0}};
  const GenicamSourceOptions o = GenicamSourceOptions::FromConfig(src);
  EXPECT_EQ(o.uri, "192.168.10.20");
  EXPECT_EQ(o.pixel_format, "Mono8");
  EXPECT_EQ(o.roi, (std::vector<int>{0, 0, 320, 240}));
  EXPECT_DOUBLE_EQ(o.fps, 9.0);
  EXPECT_EQ(o.packet_size, 1500);
  EXPECT_DOUBLE_EQ(o.timeout_s, 2.0);
  nlohmann::json bad = src;
  bad["roi"] = {0, 0, 320};
  EXPECT_THROW(GenicamSourceOptions::FromConfig(bad), InvalidArgument);
  bad = src;
  bad["uri"] = "";
  EXPECT_THROW(GenicamSourceOptions::FromConfig(bad), InvalidArgument);
  bad = src;
  bad["timeout_s"] = "soon";
  try {
    GenicamSourceOptions::FromConfig(bad);
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("camera.source.timeout_s"), std::string::npos) << e.what();
  }
}

TEST_F(GenicamSourceTest, GvcpProbeAnswersOnlyWhenACameraIsThere) {
  EXPECT_FALSE(GvcpAnswers(kLoopback, 0.1));  // the port is ours (the lock) and nothing holds it
  EXPECT_FALSE(GvcpAnswers("not an address", 0.1));
  ASSERT_TRUE(camera_.Start(serial_));
  EXPECT_TRUE(GvcpAnswers(kLoopback, 0.5));
  camera_.Kill();
  EXPECT_FALSE(GvcpAnswers(kLoopback, 0.1));
  try {
    OpenGenicamSource(Options(), queue_);
    FAIL() << "opened a camera that is not there";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1"), std::string::npos) << e.what();
  }
}

TEST_F(GenicamSourceTest, TheFirstOpenWaitsOpenTimeoutForACameraThatIsStillStarting) {
  // No camera yet: with open_timeout_s the open retries, and succeeds once the camera answers.
  GenicamSourceOptions o = Options();
  o.open_timeout_s = 20.0;
  // The open on another thread; the camera from this one (its PR_SET_PDEATHSIG fires when the thread
  // that started it ends).
  const double t0 = SteadySeconds();
  std::unique_ptr<GenicamSource> source;
  std::string error;
  std::thread opener([&] {
    try {
      source = OpenGenicamSource(o, queue_);
    } catch (const std::exception& e) {
      error = e.what();
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  EXPECT_TRUE(camera_.Start(serial_));
  opener.join();
  EXPECT_EQ(error, "");
  ASSERT_NE(source, nullptr);
  EXPECT_GE(SteadySeconds() - t0, 1.4);                 // it did wait for the camera
  EXPECT_NE(source->device().find(serial_), std::string::npos) << source->device();
  EXPECT_EQ(Collect(queue_, 3, 10.0).size(), 3u);
  // Aravis's packet thread got the asked priority, or says why not (no CAP_SYS_NICE).
  const std::string priority = source->info().at("stream_priority").get<std::string>();
  EXPECT_NE(priority, "not started");
  if (::geteuid() == 0) {
    EXPECT_EQ(priority, "ok");
  }
  source->Stop();
}

TEST_F(GenicamSourceTest, TheFirstOpenGivesUpAfterOpenTimeoutNamingTheCameraAndTheAttempts) {
  GenicamSourceOptions o = Options();
  o.open_timeout_s = 1.0;
  const double t0 = SteadySeconds();
  try {
    OpenGenicamSource(o, queue_);
    FAIL() << "opened a camera that is not there";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("127.0.0.1"), std::string::npos) << what;
    EXPECT_NE(what.find("attempts in"), std::string::npos) << what;
  }
  const double waited = SteadySeconds() - t0;
  EXPECT_GE(waited, 1.0);
  EXPECT_LT(waited, 15.0);
}

TEST(GenicamSourceOptions, BuffersPriorityAndOpenTimeoutFromTheCellConfig) {
  const nlohmann::json src = {{"uri", "192.168.10.20"}, {"n_buffers", 64}, {"stream_nice", -5},
                              {"open_timeout_s", 12.5}};
  const GenicamSourceOptions o = GenicamSourceOptions::FromConfig(src);
  EXPECT_EQ(o.n_buffers, 64);
  EXPECT_EQ(o.stream_nice, -5);
  EXPECT_DOUBLE_EQ(o.open_timeout_s, 12.5);
  for (const auto& [key, value] : std::vector<std::pair<std::string, nlohmann::json>>{
           {"n_buffers", 1}, {"n_buffers", 5000}, {"stream_nice", -21}, {"stream_nice", 20}, {"open_timeout_s", -1.0}}) {
    nlohmann::json bad = src;
    bad[key] = value;
    try {
      GenicamSourceOptions::FromConfig(bad);
      ADD_FAILURE() << key << " = " << value.dump() << " accepted";
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find("camera.source." + key), std::string::npos) << e.what();
    }
  }
}

// ---- CameraClockMapper on synthetic clocks --------------------------------------------

// A camera clock with offset and drift against the host, frames with random transport latency
// (1 ms + exponential, 2 ms mean, and a 60 ms stall every 50 frames): the mapped time must track the
// true host time of each exposure plus the smallest latency.
double WorstMappingError(double drift, double max_drift, int frames) {
  std::mt19937 rng(7);
  std::exponential_distribution<double> extra(1.0 / 0.002);
  CameraClockMapper mapper(max_drift);
  const double t_host0 = 1000.0, min_latency = 0.001, period = 1.0 / 30;
  double worst = 0.0, previous = -1e300;
  for (int k = 0; k < frames; ++k) {
    const double t_true = t_host0 + k * period;              // exposure, host clock (s)
    const double t_cam = 5e8 + (t_true - t_host0) * (1.0 + drift);  // camera clock (s), ~16 years in
    double latency = min_latency + extra(rng);
    if (k % 50 == 25) latency += 0.060;
    const double mapped = mapper.Map(static_cast<std::int64_t>(std::llround(t_cam * 1e9)), t_true + latency);
    EXPECT_GT(mapped, previous) << "frame " << k;
    EXPECT_LE(mapped, t_true + latency + 1e-9) << "frame " << k;
    previous = mapped;
    if (k >= 300) worst = std::max(worst, std::abs(mapped - (t_true + min_latency)));
  }
  return worst;
}

TEST(CameraClockMapper, TracksACameraClockFasterOrSlowerThanTheHost) {
  // 150 ppm either way, followed with 200 ppm: within 1.5 ms of exposure + smallest latency.
  EXPECT_LT(WorstMappingError(+150e-6, 2e-4, 3000), 0.0015);
  EXPECT_LT(WorstMappingError(-150e-6, 2e-4, 3000), 0.0015);
  EXPECT_LT(WorstMappingError(0.0, 2e-4, 3000), 0.0015);
  // Without the allowed rise a slower camera clock drifts away (the test can fail): > 10 ms.
  EXPECT_GT(WorstMappingError(-150e-6, 0.0, 3000), 0.010);
}

TEST(CameraClockMapper, StartsAgainWhenTheCameraClockJumpsBack) {
  CameraClockMapper m;
  EXPECT_DOUBLE_EQ(m.Map(10'000'000'000, 50.0), 50.0);  // the first frame: its arrival
  EXPECT_NEAR(m.Map(10'033'000'000, 50.034), 50.033, 1e-4);  // offset risen by <= 2e-4 s/s
  EXPECT_NEAR(m.Map(10'066'000'000, 50.0665), 50.066, 1e-4);
  // Power-cycled camera: its clock restarts near 0.
  EXPECT_DOUBLE_EQ(m.Map(1'000'000, 60.0), 60.0);
  EXPECT_EQ(m.restarts(), 1);
  EXPECT_NEAR(m.Map(34'333'333, 60.0345), 60.0333333, 1e-4);
  m.Reset();
  EXPECT_DOUBLE_EQ(m.Map(5, 70.0), 70.0);
}

}  // namespace
}  // namespace arcloop::daemon
