// C++ -> Python -> C++ over Zenoh on loopback: publish rate and round-trip latency
// through the embedded-CPython Bus and a Python echo peer (python -m arcloop.bus.echo).
// Prints one JSON object; bench/bus_roundtrip_bench.py runs it next to the pure-Python
// baseline and prints both side by side.
#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <mutex>
#include <string>
#include <vector>

#include "../cpp/tests/support/subprocess.h"
#include "arcloop/bus/embedded_python.h"
#include "arcloop/bus/zenoh_bus.h"

using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  const int rtt_count = argc > 1 ? std::stoi(argv[1]) : 2000;
  const int rate_count = argc > 2 ? std::stoi(argv[2]) : 20000;
  const size_t payload_size = argc > 3 ? std::stoul(argv[3]) : 64;
  arcloop::EmbeddedPython python;
  {
    const std::string endpoint = "tcp/127.0.0.1:" + std::to_string(arcloop::testing::FreeTcpPort());
    arcloop::ZenohOptions opts;
    opts.listen = {endpoint};
    auto bus = arcloop::OpenZenohBus(opts);
    std::mutex mu;
    std::condition_variable cv;
    long received = 0;
    auto sub = bus->Subscribe("arcloop/bench/pong", [&](const arcloop::Sample&) {
      std::lock_guard<std::mutex> lock(mu);
      ++received;
      cv.notify_all();
    });
    auto pub = bus->DeclarePublisher("arcloop/bench/ping", arcloop::Delivery::kReliable);
    arcloop::testing::Subprocess echo({ARCLOOP_PYTHON_EXECUTABLE, "-m", "arcloop.bus.echo", "--connect", endpoint,
                                       "--in", "arcloop/bench/ping", "--out", "arcloop/bench/pong"});
    if (!echo.WaitForLine("ready", 20.0)) {
      std::fprintf(stderr, "echo peer did not start\n");
      return 1;
    }
    const std::string payload(payload_size, 'x');
    auto wait_for = [&](long n, double timeout_s) {
      std::unique_lock<std::mutex> lock(mu);
      return cv.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] { return received >= n; });
    };
    bool ok = false;
    for (int i = 0; i < 400 && !ok; ++i) {  // warm-up until routes exist
      pub->Put(payload);
      ok = wait_for(1, 0.05);
    }
    if (!ok) return 1;
    wait_for(1000000, 0.3);  // drain stray warm-ups
    std::vector<double> rtt_us;
    rtt_us.reserve(rtt_count);
    for (int i = 0; i < rtt_count; ++i) {
      long target;
      {
        std::lock_guard<std::mutex> lock(mu);
        target = received + 1;
      }
      const auto t0 = Clock::now();
      pub->Put(payload);
      if (!wait_for(target, 5.0)) return 1;
      rtt_us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
    }
    std::sort(rtt_us.begin(), rtt_us.end());
    long before;
    {
      std::lock_guard<std::mutex> lock(mu);
      before = received;
    }
    const auto t0 = Clock::now();
    for (int i = 0; i < rate_count; ++i) pub->Put(payload);
    const double put_s = std::chrono::duration<double>(Clock::now() - t0).count();
    wait_for(before + rate_count, 60.0);
    const double echo_s = std::chrono::duration<double>(Clock::now() - t0).count();
    long got;
    {
      std::lock_guard<std::mutex> lock(mu);
      got = received - before;
    }
    std::printf(
        "{\"impl\": \"cpp_bus\", \"payload_bytes\": %zu, \"rtt_p50_us\": %.1f, \"rtt_p99_us\": %.1f, "
        "\"publish_rate_hz\": %.0f, \"echo_rate_hz\": %.0f, \"echoed\": %ld, \"sent\": %d}\n",
        payload_size, rtt_us[rtt_us.size() / 2], rtt_us[std::min(rtt_us.size() - 1, rtt_us.size() * 99 / 100)],
        rate_count / put_s, got / echo_s, got, rate_count);
    echo.Stop(SIGTERM, 5.0);
    sub->Undeclare();
    bus->Close();
  }
  return 0;
}
