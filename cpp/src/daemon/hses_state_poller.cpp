#include "arcloop/daemon/hses_state_poller.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include "arcloop/daemon/steady_clock.h"
#include "arcloop/kinematics/kinematics.h"

namespace arcloop::daemon {

namespace {

constexpr int kErrNone = 0;
constexpr int kErrTimeout = 1;
constexpr int kErrBad = 2;

template <std::size_t N>
void CopyPulsesPerDegree(Machine m, std::array<double, N>* out) {
  const Eigen::VectorXd ppd = DefaultPulsesPerDegree(m);
  for (std::size_t i = 0; i < N; ++i) (*out)[i] = ppd[static_cast<Eigen::Index>(i)];
}

template <std::size_t N>
void CheckPulsesPerDegree(const std::array<double, N>& ppd, const char* group) {
  for (std::size_t i = 0; i < N; ++i) {
    if (!(ppd[i] > 0.0) || !std::isfinite(ppd[i]))
      throw std::runtime_error(std::string("hses state poller: ") + group + " axis " + std::to_string(i + 1) +
                               ": pulses per degree must be positive, got " + std::to_string(ppd[i]));
  }
}

// 0.0001 deg of a pulse count.
std::int32_t PulsesToDegE4(std::int32_t pulses, double pulses_per_degree) {
  return static_cast<std::int32_t>(std::lround(static_cast<double>(pulses) / pulses_per_degree * 1e4));
}

timespec ToTimespec(double seconds) {
  if (seconds < 0) seconds = 0;
  timespec ts;
  ts.tv_sec = static_cast<time_t>(seconds);
  ts.tv_nsec = static_cast<long>((seconds - static_cast<double>(ts.tv_sec)) * 1e9);
  if (ts.tv_nsec >= 1000000000L) ts.tv_nsec = 999999999L;
  return ts;
}

}  // namespace

HsesPollerOptions DefaultHsesPollerOptions() {
  HsesPollerOptions o;
  CopyPulsesPerDegree(Machine::kMA2010, &o.robot1_pulses_per_degree);
  CopyPulsesPerDegree(Machine::kMA1440, &o.robot2_pulses_per_degree);
  CopyPulsesPerDegree(Machine::kD500B, &o.station_pulses_per_degree);
  return o;
}

HsesRequest HsesStatePoller::SlotRequest(int slot) {
  switch (slot) {
    case kRobot1: return HsesPositionRequest(0, HsesRobotPulseInstance(1));
    case kRobot2: return HsesPositionRequest(0, HsesRobotPulseInstance(2));
    case kStation: return HsesPositionRequest(0, HsesStationPulseInstance(1));
    case kStatus: return HsesStatusRequest(0);
    case kJob: return HsesJobRequest(0);
  }
  return HsesRequest{};
}

const char* HsesStatePoller::SlotName(int slot) {
  switch (slot) {
    case kRobot1: return "RB1 position";
    case kRobot2: return "RB2 position";
    case kStation: return "ST1 position";
    case kStatus: return "status";
    case kJob: return "job";
  }
  return "?";
}

HsesStatePoller::HsesStatePoller(HsesPollerOptions options, Sink sink)
    : options_(std::move(options)), sink_(std::move(sink)) {
  const std::string where = "hses state poller: controller " + options_.host + ":" + std::to_string(options_.port);
  if (options_.port <= 0 || options_.port > 65535)
    throw std::runtime_error(where + ": controller.hses_port must be 1..65535");
  if (!(options_.rate_hz > 0.0) || options_.rate_hz > 10000.0)
    throw std::runtime_error(where + ": controller.state_poll_hz must be in (0, 10000], got " +
                             std::to_string(options_.rate_hz));
  if (options_.answer_timeout_s < 0.0) throw std::runtime_error(where + ": answer timeout must be >= 0");
  CheckPulsesPerDegree(options_.robot1_pulses_per_degree, "RB1");
  CheckPulsesPerDegree(options_.robot2_pulses_per_degree, "RB2");
  CheckPulsesPerDegree(options_.station_pulses_per_degree, "ST1");
  period_s_ = 1.0 / options_.rate_hz;
  timeout_s_ = options_.answer_timeout_s > 0.0 ? options_.answer_timeout_s : std::max(0.01, 4.0 * period_s_);
  n_slots_ = options_.read_job ? kSlots : kJob;
  for (int i = 0; i < kSlots; ++i) requests_[i] = SlotRequest(i);

  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(options_.port));
  if (::inet_pton(AF_INET, options_.host.c_str(), &addr.sin_addr) != 1)
    throw std::runtime_error(where + ": controller.host '" + options_.host + "' is not an IPv4 address");
  fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd_ < 0) throw std::runtime_error(where + ": socket: " + std::strerror(errno));
  // Connected: only the controller's datagrams are received, and send() needs no address.
  if (::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    const std::string err = std::strerror(errno);
    ::close(fd_);
    fd_ = -1;
    throw std::runtime_error(where + ": connect: " + err);
  }
  wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) {
    const std::string err = std::strerror(errno);
    ::close(fd_);
    fd_ = -1;
    throw std::runtime_error(where + ": eventfd: " + err);
  }
  thread_ = std::thread([this] { Run(); });
}

HsesStatePoller::~HsesStatePoller() { Stop(); }

void HsesStatePoller::Stop() {
  stop_ = true;
  if (wake_fd_ >= 0) {
    const std::uint64_t one = 1;
    (void)!::write(wake_fd_, &one, sizeof one);
  }
  if (thread_.joinable()) thread_.join();
  if (fd_ >= 0) {
    ::close(fd_);
    fd_ = -1;
  }
  if (wake_fd_ >= 0) {
    ::close(wake_fd_);
    wake_fd_ = -1;
  }
}

double HsesStatePoller::mean_round_trip_s() const {
  const long n = sets_.load();
  return n > 0 ? sum_rtt_s_.load() / static_cast<double>(n) : 0.0;
}

bool HsesStatePoller::SleepUntil(double deadline_s) {
  std::uint8_t buf[HsesLayout::kMaxPacketBytes + 1];
  for (;;) {
    if (stop_.load(std::memory_order_relaxed)) return false;
    const double left = deadline_s - SteadySeconds();
    if (left <= 0) return true;
    pollfd p[2] = {{fd_, POLLIN, 0}, {wake_fd_, POLLIN, 0}};
    const timespec ts = ToTimespec(left);
    if (::ppoll(p, 2, &ts, nullptr) <= 0) continue;
    if (p[1].revents != 0) return false;
    // Between polls only late answers arrive: drop them.
    while (::recv(fd_, buf, sizeof buf, 0) >= 0) stale_.fetch_add(1, std::memory_order_relaxed);
  }
}

void HsesStatePoller::Run() {
  double next = SteadySeconds();
  double window_start = next;
  long window_sets = 0;
  while (!stop_.load(std::memory_order_relaxed)) {
    if (!SleepUntil(next)) break;
    if (PollOnce()) ++window_sets;
    polls_.fetch_add(1, std::memory_order_relaxed);
    const double now = SteadySeconds();
    if (now - window_start >= 1.0) {
      rate_hz_.store(static_cast<double>(window_sets) / (now - window_start), std::memory_order_relaxed);
      window_start = now;
      window_sets = 0;
    }
    next += period_s_;
    // Behind by more than a period (a stall waited out the timeout): resume from now, no burst.
    if (next < now - period_s_) next = now;
  }
}

bool HsesStatePoller::PollOnce() {
  const HsesPollerOptions& o = options_;
  const double t0 = SteadySeconds();
  int sent = 0;
  const auto send_next = [&] {
    HsesRequest& r = requests_[sent++];
    r.request_id = next_request_id_;
    next_request_id_ = static_cast<std::uint8_t>(next_request_id_ == 255 ? 1 : next_request_id_ + 1);
    const auto packet = EncodeHsesRequest(r);
    // A failed send (no route, a pending ICMP error) is a lost request: its answer times out.
    (void)::send(fd_, packet.data(), packet.size(), MSG_NOSIGNAL);
  };
  // Pipelined: every request at once; sequential: the next once the previous is answered.
  if (o.pipelined) {
    while (sent < n_slots_) send_next();
  } else {
    send_next();
  }

  enum : std::uint8_t { kPending = 0, kDone = 1, kFailed = 2 };
  std::array<std::uint8_t, kSlots> state{};
  int open = n_slots_;
  bool failed = false;
  double t_positions = t0;
  double t_last = t0;
  Dx200State s;
  HsesJobInfo job;
  std::uint8_t buf[HsesLayout::kMaxPacketBytes + 1];
  const double deadline = t0 + timeout_s_;
  while (open > 0) {
    const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
    if (n < 0) {
      if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR && errno != ECONNREFUSED) break;
      const double left = deadline - SteadySeconds();
      if (left <= 0) break;
      pollfd p[2] = {{fd_, POLLIN, 0}, {wake_fd_, POLLIN, 0}};
      const timespec ts = ToTimespec(left);
      const int r = ::ppoll(p, 2, &ts, nullptr);
      if (r > 0 && p[1].revents != 0) return false;  // Stop()
      continue;
    }
    const double t = SteadySeconds();
    // Which of this poll's requests does it answer? (request id in byte 11)
    int slot = -1;
    if (n >= 12) {
      for (int i = 0; i < n_slots_; ++i)
        if (i < sent && state[i] == kPending && requests_[i].request_id == buf[11]) slot = i;
    }
    if (slot < 0) {
      if (n >= static_cast<ssize_t>(HsesLayout::kHeaderBytes) && std::memcmp(buf, "YERC", 4) == 0) {
        stale_.fetch_add(1, std::memory_order_relaxed);  // a late answer to an earlier request
      } else {
        bad_.fetch_add(1, std::memory_order_relaxed);  // not an HSES packet at all
        RecordError(kErrBad, -1, n < static_cast<ssize_t>(HsesLayout::kHeaderBytes) ? HsesDecodeStatus::kTooShort
                                                                                    : HsesDecodeStatus::kBadMagic,
                    nullptr);
      }
      if (t > deadline) break;  // a flood of strays cannot hold the poll past its timeout
      continue;
    }
    HsesAnswer a;
    HsesDecodeStatus st = DecodeHsesAnswer(buf, static_cast<std::size_t>(n), requests_[slot], &a);
    if (st == HsesDecodeStatus::kOk) {
      if (slot <= kStation) {
        HsesPosition p;
        st = DecodeHsesPosition(a, slot == kStation ? 2 : 6, &p);
        if (st == HsesDecodeStatus::kOk) {
          if (slot == kRobot1) {
            for (int k = 0; k < 6; ++k) {
              s.robot1_pulses[k] = p.axes[k];
              s.robot1_deg_e4[k] = PulsesToDegE4(p.axes[k], o.robot1_pulses_per_degree[k]);
            }
          } else if (slot == kRobot2) {
            for (int k = 0; k < 6; ++k) {
              s.robot2_pulses[k] = p.axes[k];
              s.robot2_deg_e4[k] = PulsesToDegE4(p.axes[k], o.robot2_pulses_per_degree[k]);
            }
          } else {
            for (int k = 0; k < 2; ++k) {
              s.station_pulses[k] = p.axes[k];
              s.station_deg_e4[k] = PulsesToDegE4(p.axes[k], o.station_pulses_per_degree[k]);
            }
          }
          t_positions = std::max(t_positions, t);
        }
      } else if (slot == kStatus) {
        HsesStatusWords w;
        st = DecodeHsesStatus(a, &w);
        if (st == HsesDecodeStatus::kOk) s.flags = HsesStatusToDx200Flags(w);
      } else {
        st = DecodeHsesJobInfo(a, &job);
        if (st == HsesDecodeStatus::kOk) {
          s.job_line = job.line;
          s.job_step = job.step;
        }
      }
    }
    --open;
    t_last = t;
    if (sent < n_slots_) send_next();
    if (st == HsesDecodeStatus::kOk) {
      state[slot] = kDone;
    } else {
      state[slot] = kFailed;
      failed = true;
      bad_.fetch_add(1, std::memory_order_relaxed);
      RecordError(kErrBad, slot, st, st == HsesDecodeStatus::kControllerError ? &a : nullptr);
    }
  }
  if (open > 0) {
    timeouts_.fetch_add(1, std::memory_order_relaxed);
    int missing = 0;
    while (missing < n_slots_ && state[missing] != kPending) ++missing;
    RecordError(kErrTimeout, missing, HsesDecodeStatus::kOk, nullptr);
    return false;
  }
  if (failed) return false;
  const double t_set = 0.5 * (t0 + t_positions);
  s.clock = static_cast<std::int32_t>(static_cast<std::int64_t>(std::llround(t_set * 1e3)) & 0x7fffffff);
  sink_(t_set, s);
  const double rtt = t_last - t0;
  last_rtt_s_.store(rtt, std::memory_order_relaxed);
  sum_rtt_s_.store(sum_rtt_s_.load(std::memory_order_relaxed) + rtt, std::memory_order_relaxed);
  if (rtt > max_rtt_s_.load(std::memory_order_relaxed)) max_rtt_s_.store(rtt, std::memory_order_relaxed);
  last_set_t_.store(t_set, std::memory_order_relaxed);
  sets_.fetch_add(1, std::memory_order_release);
  return true;
}

void HsesStatePoller::RecordError(int kind, int slot, HsesDecodeStatus status, const HsesAnswer* answer) {
  err_slot_.store(slot, std::memory_order_relaxed);
  err_decode_.store(static_cast<int>(status), std::memory_order_relaxed);
  err_status_.store(answer ? answer->status : 0, std::memory_order_relaxed);
  err_added_.store(answer ? answer->added_status : 0, std::memory_order_relaxed);
  err_t_.store(SteadySeconds(), std::memory_order_relaxed);
  err_kind_.store(kind, std::memory_order_release);
}

std::string HsesStatePoller::LastError() const {
  const int kind = err_kind_.load(std::memory_order_acquire);
  if (kind == kErrNone) return "";
  const int slot = err_slot_.load();
  const HsesRequest r = SlotRequest(slot);
  char what[96];
  if (slot < 0) {
    std::snprintf(what, sizeof what, "a poll (a datagram that is no HSES answer)");
  } else {
    std::snprintf(what, sizeof what, "%s (command 0x%02x instance %u)", SlotName(slot),
                  static_cast<unsigned>(r.command), static_cast<unsigned>(r.instance));
  }
  char buf[320];
  const std::string device = "HSES " + options_.host + ":" + std::to_string(options_.port);
  if (kind == kErrTimeout) {
    std::snprintf(buf, sizeof buf, "%s: no answer to %s within %.0f ms", device.c_str(), what, timeout_s_ * 1e3);
  } else {
    const auto decode = static_cast<HsesDecodeStatus>(err_decode_.load());
    if (decode == HsesDecodeStatus::kControllerError) {
      const auto status = static_cast<std::uint8_t>(err_status_.load());
      const auto added = static_cast<std::uint16_t>(err_added_.load());
      std::snprintf(buf, sizeof buf, "%s: %s refused: status 0x%02x (%s), added status 0x%04x (%s)",
                    device.c_str(), what, status, HsesStatusText(status), added, HsesAddedStatusText(added));
    } else {
      std::snprintf(buf, sizeof buf, "%s: bad answer to %s: %s", device.c_str(), what, HsesDecodeStatusName(decode));
    }
  }
  return buf;
}

nlohmann::json HsesStatePoller::StatusJson() const {
  const double last = last_set_t_.load();
  return {{"host", options_.host},
          {"port", options_.port},
          {"poll_hz", options_.rate_hz},
          {"polls", polls()},
          {"answers", answers()},
          {"timeouts", timeouts()},
          {"bad", bad()},
          {"stale", stale()},
          {"rate_hz", rate_hz()},
          {"round_trip_ms",
           {{"last", last_round_trip_s() * 1e3}, {"mean", mean_round_trip_s() * 1e3}, {"max", max_round_trip_s() * 1e3}}},
          {"last_answer_age_s", last > 0 ? nlohmann::json(SteadySeconds() - last) : nlohmann::json()},
          {"last_error", LastError()}};
}

}  // namespace arcloop::daemon
