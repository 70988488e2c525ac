// The daemon's DX200 state inputs on loopback: the HSES poller (arcloop/daemon/hses_state_poller.h)
// and one HSES position read, and the baseline, the MotoPlus UDP state stream (StateReceiver).
// bench/hses_poll_bench.py starts the twin's emulator and prints these side by side. One JSON line each:
//   hses_poll_bench latency HOST PORT N           N single RB1 position reads (0x75), one at a time
//   hses_poll_bench poll HOST PORT RATE_HZ SECONDS [sequential]   the poller for SECONDS
//   hses_poll_bench stream PORT SECONDS           the UDP state stream received on 127.0.0.1:PORT
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "arcloop/daemon/hses_state_poller.h"
#include "arcloop/daemon/state_receiver.h"
#include "arcloop/daemon/steady_clock.h"
#include "arcloop/dx200/hses_packet.h"

namespace {

using arcloop::daemon::SteadySeconds;

int Latency(const std::string& host, int port, int n) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(port));
  if (::inet_pton(AF_INET, host.c_str(), &addr.sin_addr) != 1 ||
      ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    std::fprintf(stderr, "hses_poll_bench: cannot reach %s:%d\n", host.c_str(), port);
    return 1;
  }
  std::vector<double> us;
  us.reserve(static_cast<size_t>(n));
  int lost = 0;
  std::uint8_t id = 1;
  std::uint8_t buf[arcloop::HsesLayout::kMaxPacketBytes];
  for (int i = 0; i < n + 50; ++i) {  // 50 warm-up reads
    const arcloop::HsesRequest req = arcloop::HsesPositionRequest(id, arcloop::HsesRobotPulseInstance(1));
    id = static_cast<std::uint8_t>(id == 255 ? 1 : id + 1);
    const auto pkt = arcloop::EncodeHsesRequest(req);
    const double t0 = SteadySeconds();
    ::send(fd, pkt.data(), pkt.size(), 0);
    bool ok = false;
    while (!ok) {
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, 1000) <= 0) break;
      const ssize_t m = ::recv(fd, buf, sizeof buf, 0);
      arcloop::HsesAnswer a;
      arcloop::HsesPosition pos;
      ok = m > 0 && arcloop::DecodeHsesAnswer(buf, static_cast<size_t>(m), req, &a) == arcloop::HsesDecodeStatus::kOk &&
           arcloop::DecodeHsesPosition(a, 6, &pos) == arcloop::HsesDecodeStatus::kOk;
    }
    const double dt = SteadySeconds() - t0;
    if (i < 50) continue;
    if (ok) us.push_back(dt * 1e6);
    else ++lost;
  }
  ::close(fd);
  std::sort(us.begin(), us.end());
  auto q = [&](double f) { return us.empty() ? 0.0 : us[std::min(us.size() - 1, static_cast<size_t>(f * us.size()))]; };
  const nlohmann::json out = {{"reads", n}, {"lost", lost}, {"median_us", q(0.5)}, {"p90_us", q(0.9)},
                              {"p99_us", q(0.99)}, {"max_us", us.empty() ? 0.0 : us.back()}};
  std::printf("%s\n", out.dump().c_str());
  return 0;
}

int Poll(const std::string& host, int port, double rate_hz, double seconds, bool sequential) {
  arcloop::daemon::HsesPollerOptions o = arcloop::daemon::DefaultHsesPollerOptions();
  o.host = host;
  o.port = port;
  o.rate_hz = rate_hz;
  o.pipelined = !sequential;
  long sets = 0;
  arcloop::daemon::HsesStatePoller poller(o, [&](double, const arcloop::Dx200State&) { ++sets; });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // warm-up
  const long a0 = poller.answers();
  const double t0 = SteadySeconds();
  std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
  const double reached = (poller.answers() - a0) / (SteadySeconds() - t0);
  nlohmann::json out = poller.StatusJson();
  poller.Stop();
  out["reached_hz"] = reached;
  out["pipelined"] = !sequential;
  std::printf("%s\n", out.dump().c_str());
  return 0;
}

int Stream(int port, double seconds) {
  std::atomic<long> n{0};
  arcloop::daemon::StateReceiver rx("127.0.0.1", port, [&](double, const arcloop::Dx200State&) { ++n; });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const long n0 = n.load();
  const double t0 = SteadySeconds();
  std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
  const double rate = (n.load() - n0) / (SteadySeconds() - t0);
  rx.Stop();
  const nlohmann::json out = {{"packets_per_s", rate}, {"bad", rx.bad_packets()}};
  std::printf("%s\n", out.dump().c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string mode = argc > 1 ? argv[1] : "";
  try {
    if (mode == "latency" && argc == 5) return Latency(argv[2], std::stoi(argv[3]), std::stoi(argv[4]));
    if (mode == "poll" && (argc == 6 || argc == 7))
      return Poll(argv[2], std::stoi(argv[3]), std::stod(argv[4]), std::stod(argv[5]),
                  argc == 7 && std::string(argv[6]) == "sequential");
    if (mode == "stream" && argc == 4) return Stream(std::stoi(argv[2]), std::stod(argv[3]));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hses_poll_bench: error: %s\n", e.what());
    return 1;
  }
  std::fprintf(stderr,
               "usage: hses_poll_bench latency HOST PORT N | poll HOST PORT RATE_HZ SECONDS [sequential] | "
               "stream PORT SECONDS\n");
  return 2;
}
