// The HSES state poller against a real UDP responder on 127.0.0.1: hses_responder.py, built on yrcom's
// server codec (an independent implementation), in a child process stopped by every test. And the
// daemon's wiring: controller.protocol hses -> the poller feeds the measurement path and the status.
#include "arcloop/daemon/hses_state_poller.h"

#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "../support/fake_bus.h"
#include "arcloop/daemon/cell_config.h"
#include "arcloop/daemon/daemon.h"
#include "arcloop/daemon/steady_clock.h"
#include "arcloop/kinematics/kinematics.h"

namespace arcloop::daemon {
namespace {

// A child process with stdin and stdout on pipes (line-oriented); killed when destroyed.
class Child {
 public:
  explicit Child(const std::vector<std::string>& argv) {
    int out[2];
    int in[2];
    if (::pipe(out) != 0 || ::pipe(in) != 0) throw std::runtime_error("pipe failed");
    pid_ = ::fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      ::dup2(out[1], 1);
      ::dup2(in[0], 0);
      for (int fd : {out[0], out[1], in[0], in[1]}) ::close(fd);
      sigset_t none;
      sigemptyset(&none);
      ::sigprocmask(SIG_SETMASK, &none, nullptr);
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execvp(args[0], args.data());
      ::_exit(127);
    }
    ::close(out[1]);
    ::close(in[0]);
    out_ = out[0];
    in_ = in[1];
  }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;
  ~Child() {
    if (in_ >= 0) ::close(in_);  // the responder leaves when stdin closes
    if (pid_ > 0) {
      for (int i = 0; i < 100; ++i) {
        if (::waitpid(pid_, nullptr, WNOHANG) == pid_) {
          pid_ = -1;
          break;
        }
        ::usleep(10000);
      }
      if (pid_ > 0) {
        ::kill(pid_, SIGKILL);
        ::waitpid(pid_, nullptr, 0);
      }
    }
    if (out_ >= 0) ::close(out_);
  }
  /// One line of stdout (without '\n'), or "" on timeout/EOF.
  std::string ReadLine(double timeout_s) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    std::string line;
    for (;;) {
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) return "";
      pollfd p{out_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) return "";
      char c;
      if (::read(out_, &c, 1) != 1) return "";
      if (c == '\n') return line;
      line.push_back(c);
    }
  }
  /// Sends `sig` and waits up to `timeout_s` for the exit (SIGKILL after that, in the destructor).
  void Terminate(int sig, double timeout_s) {
    if (pid_ <= 0) return;
    ::kill(pid_, sig);
    const double end = SteadySeconds() + timeout_s;
    while (SteadySeconds() < end) {
      if (::waitpid(pid_, nullptr, WNOHANG) == pid_) {
        pid_ = -1;
        return;
      }
      ::usleep(10000);
    }
  }
  void WriteLine(const std::string& line) {
    const std::string l = line + "\n";
    ASSERT_EQ(::write(in_, l.data(), l.size()), static_cast<ssize_t>(l.size()));
  }

 private:
  pid_t pid_{-1};
  int out_{-1};
  int in_{-1};
};

// The responder: starts, reports its port; Send() changes its behaviour (and waits for its ack).
class Responder {
 public:
  Responder()
      : child_({ARCLOOP_PYTHON_EXECUTABLE, ARCLOOP_SOURCE_DIR "/cpp/tests/daemon/hses_responder.py"}) {
    const std::string line = child_.ReadLine(20.0);
    if (line.empty())
      throw std::runtime_error("hses_responder.py did not start (is yrcom installed in the venv? pip install yrcom)");
    port_ = nlohmann::json::parse(line).at("port").get<int>();
  }
  int port() const { return port_; }
  nlohmann::json Send(const nlohmann::json& msg) {
    child_.WriteLine(msg.dump());
    const std::string line = child_.ReadLine(10.0);
    if (line.empty()) throw std::runtime_error("hses_responder.py did not answer " + msg.dump());
    return nlohmann::json::parse(line);
  }

 private:
  Child child_;
  int port_{0};
};

// What the sink saw.
struct Seen {
  std::mutex mu;
  std::vector<double> t;
  std::vector<Dx200State> states;
  StateReceiver::Sink sink() {
    return [this](double t_host_s, const Dx200State& s) {
      std::lock_guard<std::mutex> lock(mu);
      t.push_back(t_host_s);
      states.push_back(s);
    };
  }
  size_t size() {
    std::lock_guard<std::mutex> lock(mu);
    return t.size();
  }
};

HsesPollerOptions Options(int port, double rate_hz = 200.0) {
  HsesPollerOptions o = DefaultHsesPollerOptions();
  o.host = "127.0.0.1";
  o.port = port;
  o.rate_hz = rate_hz;
  return o;
}

void SleepS(double s) { std::this_thread::sleep_for(std::chrono::duration<double>(s)); }

// Waits until `pred` or the timeout (s).
template <typename Pred>
bool WaitFor(Pred pred, double timeout_s) {
  const double end = SteadySeconds() + timeout_s;
  while (SteadySeconds() < end) {
    if (pred()) return true;
    SleepS(0.005);
  }
  return pred();
}

int FreeUdpPort() {
  int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  ::close(fd);
  return ntohs(addr.sin_port);
}

// ---- the poller ---------------------------------------------------------------------------------

TEST(HsesStatePoller, DeliversTheServersPositionsStatusAndJobLine) {
  for (const char* layout : {"yrcom", "manual"}) {
    SCOPED_TRACE(layout);
    Responder server;
    server.Send({{"layout", layout},
                 {"positions", {{"1", {36000, -18000, 9000, -1, 2, -3}}, {"2", {11, 22, 33, 44, 55, 66}},
                                {"21", {70000, -80000}}}},
                 {"status", {0x08 | 0x04, 0x40}},
                 {"job", {"LAYER_003", 57, 12}}});
    Seen seen;
    HsesStatePoller poller(Options(server.port()), seen.sink());
    ASSERT_TRUE(WaitFor([&] { return seen.size() >= 5; }, 5.0)) << poller.LastError();
    poller.Stop();
    std::lock_guard<std::mutex> lock(seen.mu);
    const Dx200State& s = seen.states.back();
    const std::int32_t rb1[6] = {36000, -18000, 9000, -1, 2, -3};
    const Eigen::VectorXd ppd1 = DefaultPulsesPerDegree(Machine::kMA2010);
    for (int k = 0; k < 6; ++k) {
      EXPECT_EQ(s.robot1_pulses[k], rb1[k]) << "RB1 axis " << k + 1;
      EXPECT_EQ(s.robot1_deg_e4[k], std::lround(rb1[k] / ppd1[k] * 1e4)) << "RB1 axis " << k + 1;
      EXPECT_EQ(s.robot2_pulses[k], 11 * (k + 1)) << "RB2 axis " << k + 1;
    }
    EXPECT_EQ(s.station_pulses[0], 70000);
    EXPECT_EQ(s.station_pulses[1], -80000);
    const Eigen::VectorXd ppd_st = DefaultPulsesPerDegree(Machine::kD500B);
    EXPECT_NEAR(s.StationRad()[0], 70000 / ppd_st[0] * M_PI / 180, 1e-5);
    EXPECT_EQ(s.flags, static_cast<std::uint32_t>(kDx200Running | kDx200Auto | kDx200ServoOn));
    EXPECT_TRUE(s.running());
    EXPECT_EQ(s.job_line, 57);
    EXPECT_EQ(s.job_step, 12);
    EXPECT_EQ(poller.timeouts(), 0);
    EXPECT_EQ(poller.bad(), 0);
    EXPECT_EQ(poller.LastError(), "");
    for (size_t i = 1; i < seen.t.size(); ++i) EXPECT_GT(seen.t[i], seen.t[i - 1]);
  }
}

TEST(HsesStatePoller, ReachesTheConfiguredRate) {
  Responder server;
  Seen seen;
  HsesStatePoller poller(Options(server.port(), 200.0), seen.sink());
  ASSERT_TRUE(WaitFor([&] { return seen.size() >= 1; }, 5.0)) << poller.LastError();
  const long a0 = poller.answers();
  const double t0 = SteadySeconds();
  SleepS(2.2);
  const double rate = (poller.answers() - a0) / (SteadySeconds() - t0);
  const nlohmann::json status = poller.StatusJson();
  poller.Stop();
  std::printf("HSES poll rate %.1f Hz (target 200), last-second rate %.1f Hz, round trip mean %.3f ms max %.3f ms\n",
              rate, status["rate_hz"].get<double>(), status["round_trip_ms"]["mean"].get<double>(),
              status["round_trip_ms"]["max"].get<double>());
  // The pacing: never above the configured rate. Below it, only the brief's floor (100 Hz) is asserted: a
  // loaded 2-core machine delays polls (150 Hz failed under ctest -j2), and the achieved rate is a figure
  // for bench/hses_poll_bench.py, not for a unit test.
  EXPECT_GT(rate, 100.0);
  EXPECT_LT(rate, 205.0);
  EXPECT_GT(status["rate_hz"].get<double>(), 100.0);
  EXPECT_EQ(status["polls"].get<long>(), status["answers"].get<long>() + status["timeouts"].get<long>());
  const nlohmann::json stats = server.Send({{"stats", true}});
  // One status, one job read and three position reads per poll.
  EXPECT_EQ(stats["requests"]["0x75"].get<long>(), 3 * stats["requests"]["0x72"].get<long>());
  EXPECT_EQ(stats["requests"]["0x73"].get<long>(), stats["requests"]["0x72"].get<long>());
}

TEST(HsesStatePoller, StampsEachSetWithTheHostSteadyClock) {
  // The responder writes its time.monotonic() (CLOCK_MONOTONIC, the steady clock's source) at the
  // moment it answers RB1 into RB1's axis 1 (us): the set's stamp lies within the round trip of it.
  Responder server;
  server.Send({{"mode", "clock"}});
  Seen seen;
  HsesStatePoller poller(Options(server.port()), seen.sink());
  ASSERT_TRUE(WaitFor([&] { return seen.size() >= 50; }, 10.0)) << poller.LastError();
  poller.Stop();
  std::lock_guard<std::mutex> lock(seen.mu);
  const double max_rtt = poller.max_round_trip_s();
  int within = 0;
  for (size_t i = 0; i < seen.t.size(); ++i) {
    const std::int64_t host_us = std::llround(seen.t[i] * 1e6) & 0x7fffffff;
    std::int64_t d = host_us - seen.states[i].robot1_pulses[0];
    if (d > (1ll << 30)) d -= 1ll << 31;
    if (d < -(1ll << 30)) d += 1ll << 31;
    if (std::abs(static_cast<double>(d)) * 1e-6 <= 0.5 * max_rtt + 1e-4) ++within;
    EXPECT_LT(std::abs(static_cast<double>(d)) * 1e-6, max_rtt + 1e-3) << "set " << i;
  }
  EXPECT_GT(within, static_cast<int>(seen.t.size() * 9 / 10));
}

TEST(HsesStatePoller, AStallIsACountedGapNotACrash) {
  Responder server;
  Seen seen;
  HsesStatePoller poller(Options(server.port()), seen.sink());
  ASSERT_TRUE(WaitFor([&] { return seen.size() >= 5; }, 5.0));
  server.Send({{"mode", "stall"}});
  SleepS(0.05);
  const size_t before = seen.size();
  SleepS(0.4);
  EXPECT_LE(seen.size(), before + 1) << "no set while the controller does not answer";
  EXPECT_GT(poller.timeouts(), 5);
  EXPECT_NE(poller.LastError().find("no answer to RB1 position (command 0x75 instance 1)"), std::string::npos)
      << poller.LastError();
  EXPECT_NE(poller.LastError().find("HSES 127.0.0.1:" + std::to_string(server.port())), std::string::npos);
  EXPECT_LT(poller.rate_hz(), 150.0);
  server.Send({{"mode", "normal"}});
  ASSERT_TRUE(WaitFor([&] { return seen.size() >= before + 20; }, 5.0)) << "polling resumes";
  poller.Stop();
  std::lock_guard<std::mutex> lock(seen.mu);
  double gap = 0;
  for (size_t i = 1; i < seen.t.size(); ++i) gap = std::max(gap, seen.t[i] - seen.t[i - 1]);
  EXPECT_GT(gap, 0.3) << "the stall is a gap in the joint states";
}

TEST(HsesStatePoller, ARefusedReadIsCountedAndNamed) {
  for (const char* layout : {"yrcom", "manual"}) {
    SCOPED_TRACE(layout);
    Responder server;
    server.Send({{"mode", "error"}, {"layout", layout}});
    Seen seen;
    HsesStatePoller poller(Options(server.port()), seen.sink());
    ASSERT_TRUE(WaitFor([&] { return poller.bad() >= 5; }, 5.0));
    EXPECT_EQ(seen.size(), 0u) << "an incomplete set never reaches the sink";
    EXPECT_EQ(poller.answers(), 0);
    const std::string err = poller.LastError();
    EXPECT_NE(err.find("RB2 position (command 0x75 instance 2) refused: status 0x1f"), std::string::npos) << err;
    EXPECT_NE(err.find("added status 0xa001 (instance error)"), std::string::npos) << err;
    server.Send({{"mode", "normal"}});
    EXPECT_TRUE(WaitFor([&] { return seen.size() >= 5; }, 5.0));
  }
}

TEST(HsesStatePoller, MalformedAnswersAreCountedNeverDelivered) {
  Responder server;
  server.Send({{"mode", "garbage"}});
  Seen seen;
  HsesStatePoller poller(Options(server.port()), seen.sink());
  ASSERT_TRUE(WaitFor([&] { return poller.bad() >= 5; }, 5.0));
  EXPECT_EQ(seen.size(), 0u);
  EXPECT_NE(poller.LastError().find("is no HSES answer"), std::string::npos) << poller.LastError();
  EXPECT_EQ(poller.StatusJson()["bad"].get<long>() >= 5, true);
  server.Send({{"mode", "normal"}});
  EXPECT_TRUE(WaitFor([&] { return seen.size() >= 5; }, 5.0));
}

TEST(HsesStatePoller, LateAnswersAreDroppedAsStale) {
  Responder server;
  server.Send({{"mode", "late"}, {"delay_s", 0.05}});
  Seen seen;
  HsesPollerOptions o = Options(server.port(), 50.0);
  o.answer_timeout_s = 0.01;
  HsesStatePoller poller(o, seen.sink());
  ASSERT_TRUE(WaitFor([&] { return poller.stale() >= 10 && poller.timeouts() >= 5; }, 5.0));
  EXPECT_EQ(seen.size(), 0u) << "an answer after the timeout belongs to no set";
  server.Send({{"mode", "normal"}});
  EXPECT_TRUE(WaitFor([&] { return seen.size() >= 5; }, 5.0));
}

TEST(HsesStatePoller, NoControllerCountsTimeoutsAndStopsPromptly) {
  Seen seen;
  HsesStatePoller poller(Options(FreeUdpPort(), 100.0), seen.sink());
  ASSERT_TRUE(WaitFor([&] { return poller.timeouts() >= 5; }, 5.0));
  EXPECT_EQ(poller.answers(), 0);
  EXPECT_TRUE(poller.StatusJson()["last_answer_age_s"].is_null());
  const double t = SteadySeconds();
  poller.Stop();
  EXPECT_LT(SteadySeconds() - t, 0.2);
  poller.Stop();  // idempotent
}

TEST(HsesStatePoller, StopIsPromptAtALowRate) {
  Responder server;
  Seen seen;
  HsesStatePoller poller(Options(server.port(), 1.0), seen.sink());
  ASSERT_TRUE(WaitFor([&] { return seen.size() >= 1; }, 5.0));
  const double t = SteadySeconds();
  poller.Stop();
  EXPECT_LT(SteadySeconds() - t, 0.2);
}

TEST(HsesStatePoller, SequentialRequestsAndNoJobReadWorkToo) {
  Responder server;
  Seen seen;
  HsesPollerOptions o = Options(server.port());
  o.pipelined = false;
  o.read_job = false;
  HsesStatePoller poller(o, seen.sink());
  ASSERT_TRUE(WaitFor([&] { return seen.size() >= 20; }, 5.0)) << poller.LastError();
  poller.Stop();
  const nlohmann::json stats = server.Send({{"stats", true}});
  EXPECT_FALSE(stats["requests"].contains("0x73"));
  // Three position reads per status read (Stop() may cut the last poll short).
  const long positions = stats["requests"]["0x75"].get<long>();
  const long statuses = stats["requests"]["0x72"].get<long>();
  EXPECT_GE(positions, 3 * (statuses - 1));
  EXPECT_LE(positions, 3 * statuses + 3);
  std::lock_guard<std::mutex> lock(seen.mu);
  EXPECT_EQ(seen.states.back().job_line, 0);
  EXPECT_EQ(seen.states.back().robot2_pulses[5], 66);
}

TEST(HsesStatePoller, BadOptionsThrowNamingTheKey) {
  const auto message = [](HsesPollerOptions o) {
    try {
      HsesStatePoller p(o, [](double, const Dx200State&) {});
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  HsesPollerOptions o = Options(10040);
  o.host = "dx200.local";
  EXPECT_NE(message(o).find("controller.host 'dx200.local' is not an IPv4 address"), std::string::npos);
  o = Options(0);
  EXPECT_NE(message(o).find("controller.hses_port"), std::string::npos);
  o = Options(10040, 0.0);
  EXPECT_NE(message(o).find("controller.state_poll_hz"), std::string::npos);
  o = Options(10040);
  o.station_pulses_per_degree[1] = 0;
  EXPECT_NE(message(o).find("ST1 axis 2: pulses per degree must be positive"), std::string::npos);
}

// ---- against the twin's DX200 emulator ---------------------------------------------------------

// Linear interpolation of a host-stamped series at t (false outside it).
bool Interpolate(const std::vector<double>& t, const std::vector<Dx200State>& s, double at, Eigen::Matrix<double, 6, 1>* q) {
  const auto it = std::lower_bound(t.begin(), t.end(), at);
  if (it == t.begin() || it == t.end()) return false;
  const size_t i = static_cast<size_t>(it - t.begin());
  const double w = (at - t[i - 1]) / (t[i] - t[i - 1]);
  *q = (1 - w) * s[i - 1].Robot1Rad() + w * s[i].Robot1Rad();
  return true;
}

TEST(HsesStatePollerTwin, FollowsAMovingRobotLikeTheTwinsUdpStream) {
  // The same emulator streams its state over UDP (the MotoPlus packet, every 4 ms) and answers HSES:
  // while RB1 moves, the poller's host-stamped joints must match the stream's at the same host time.
  Seen udp;
  StateReceiver receiver("127.0.0.1", 0, udp.sink());
  Child emulator({ARCLOOP_PYTHON_EXECUTABLE, "-m", "arcloop", "twin", "dx200", "--state-to",
                  "127.0.0.1:" + std::to_string(receiver.port()), "--hses-port", "0"});
  const std::string ready_line = emulator.ReadLine(30.0);
  ASSERT_FALSE(ready_line.empty()) << "arcloop twin dx200 did not start";
  const nlohmann::json ready = nlohmann::json::parse(ready_line);
  ASSERT_TRUE(ready.contains("hses_port")) << ready_line;
  Seen hses;
  HsesStatePoller poller(Options(ready.at("hses_port").get<int>(), 200.0), hses.sink());
  ASSERT_TRUE(WaitFor([&] { return hses.size() >= 5; }, 5.0)) << poller.LastError();
  Child job({ARCLOOP_PYTHON_EXECUTABLE, ARCLOOP_SOURCE_DIR "/cpp/tests/daemon/hses_twin_job.py",
             std::to_string(ready.at("command_port").get<int>()), std::to_string(ready.at("ftp_port").get<int>())});
  ASSERT_EQ(job.ReadLine(30.0), "started");
  ASSERT_EQ(job.ReadLine(60.0), "done");
  SleepS(0.1);
  poller.Stop();
  receiver.Stop();
  emulator.Terminate(SIGTERM, 5.0);

  std::lock_guard<std::mutex> l1(hses.mu);
  std::lock_guard<std::mutex> l2(udp.mu);
  ASSERT_GT(udp.t.size(), 100u);
  EXPECT_EQ(poller.bad(), 0);
  // Compare where RB1 moves: the difference in time units (|dq| / |dq/dt| of the stream).
  std::vector<double> lag_s;
  int running_both = 0;
  int running_hses = 0;
  int same_line = 0;
  for (size_t i = 0; i < hses.t.size(); ++i) {
    Eigen::Matrix<double, 6, 1> q_udp;
    Eigen::Matrix<double, 6, 1> q_a;
    Eigen::Matrix<double, 6, 1> q_b;
    const double t = hses.t[i];
    if (!Interpolate(udp.t, udp.states, t, &q_udp) || !Interpolate(udp.t, udp.states, t - 0.01, &q_a) ||
        !Interpolate(udp.t, udp.states, t + 0.01, &q_b))
      continue;
    const auto near = std::lower_bound(udp.t.begin(), udp.t.end(), t) - udp.t.begin();
    const Dx200State& u = udp.states[static_cast<size_t>(near)];
    if (hses.states[i].running()) {
      ++running_hses;
      if (u.running()) ++running_both;
      if (u.job_line == hses.states[i].job_line) ++same_line;
    }
    const double speed = (q_b - q_a).norm() / 0.02;  // rad/s
    if (speed < 0.05) continue;
    lag_s.push_back((hses.states[i].Robot1Rad() - q_udp).norm() / speed);
  }
  ASSERT_GT(lag_s.size(), 100u) << "RB1 moved for less than 0.5 s of polls";
  std::sort(lag_s.begin(), lag_s.end());
  const double median = lag_s[lag_s.size() / 2];
  const double p90 = lag_s[lag_s.size() * 9 / 10];
  std::printf("HSES vs UDP stream while RB1 moves: %zu sets, time offset median %.2f ms, p90 %.2f ms\n",
              lag_s.size(), median * 1e3, p90 * 1e3);
  // One stream tick is 4 ms; the stream's own arrival stamps and the poll's midpoint both lie within
  // a tick of the controller's sample.
  EXPECT_LT(median, 0.004);
  EXPECT_LT(p90, 0.010);
  ASSERT_GT(running_hses, 100);
  EXPECT_GT(running_both, running_hses * 9 / 10) << "status running agrees with the stream's flags";
  EXPECT_GT(same_line, running_hses * 8 / 10) << "0x73 job line agrees with the stream's";
}

// ---- the daemon's wiring --------------------------------------------------------------------------

// The resolved cell config (arcloop.config.cell, the one schema) of a YAML text, via the venv's python.
CellConfig ResolvedConfig(const std::string& yaml) {
  char dir_template[] = "/tmp/arcloop_hses_test_XXXXXX";
  const std::string dir = ::mkdtemp(dir_template);
  const std::string path = dir + "/cell.yaml";
  std::ofstream(path) << yaml;
  Child py({ARCLOOP_PYTHON_EXECUTABLE, "-c",
            "import sys; from arcloop.config.cell import cell_config_json; print(cell_config_json(sys.argv[1]))",
            path});
  const std::string line = py.ReadLine(30.0);
  std::remove(path.c_str());
  ::rmdir(dir.c_str());
  if (line.empty()) throw std::runtime_error("arcloop.config.cell did not resolve the test config");
  CellConfig cfg;
  cfg.raw = nlohmann::json::parse(line);
  cfg.cell = cfg.raw.at("cell").get<std::string>();
  cfg.digest = cfg.raw.at("_digest").get<std::string>();
  cfg.source = cfg.raw.at("_source").get<std::string>();
  return cfg;
}

std::string CellYaml(int hses_port, const std::string& camera_kind) {
  return "cell: hsestest\n"
         "controller:\n"
         "  kind: dx200\n"
         "  protocol: hses\n"
         "  host: 127.0.0.1\n"
         "  hses_port: " + std::to_string(hses_port) + "\n"
         "  state_poll_hz: 100\n"
         "urdf: " ARCLOOP_SOURCE_DIR "/urdf/cell.urdf\n"
         "camera:\n"
         "  source:\n"
         "    kind: " + camera_kind + "\n"
         "    uri: " ARCLOOP_SOURCE_DIR "/fixtures/ir_frames/aluminium\n"
         "    fps: 5\n"
         "    bit_depth: 8\n";
}

TEST(HsesDaemonWiring, ProtocolHsesPollsInsteadOfTheUdpStream) {
  Responder server;
  server.Send({{"positions", {{"1", {1, 2, 3, 4, 5, 6}}, {"2", {7, 8, 9, 10, 11, 12}}, {"21", {13, 14}}}}});
  arcloop::testing::FakeBus bus;
  Daemon daemon(bus, ResolvedConfig(CellYaml(server.port(), "files")));
  ASSERT_NE(daemon.hses_poller(), nullptr);
  EXPECT_EQ(daemon.state_port(), 0) << "no UDP state stream socket";
  ASSERT_TRUE(WaitFor([&] { return daemon.Status()["hses"]["answers"].get<long>() >= 20; }, 5.0))
      << daemon.Status().dump();
  const nlohmann::json status = daemon.Status();
  daemon.Stop();
  EXPECT_EQ(status["state_source"], "hses");
  const nlohmann::json& h = status["hses"];
  for (const char* k : {"polls", "answers", "timeouts", "bad", "rate_hz"}) EXPECT_TRUE(h.contains(k)) << k;
  EXPECT_EQ(h["port"].get<int>(), server.port());
  EXPECT_EQ(h["poll_hz"].get<double>(), 100.0);
  EXPECT_EQ(h["bad"].get<long>(), 0);
  // The poller feeds the measurement path's joint-state buffer (what the supervisor watches).
  EXPECT_GE(status["measurement"]["joint_states"].get<long>(), 20);
}

TEST(HsesDaemonWiring, RefusesTheTwinCameraWhoseFramesCarryControllerTime) {
  arcloop::testing::FakeBus bus;
  try {
    Daemon daemon(bus, ResolvedConfig(CellYaml(FreeUdpPort(), "twin")));
    FAIL() << "expected an error";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("controller.protocol hses"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("camera.source.kind twin"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace arcloop::daemon
