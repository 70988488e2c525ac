// DX200 state packet decode (the daemon's per-datagram path) against a plain 136-byte memcpy into a
// word array (the least any decoder must do). Medians of 9 runs of 100000 decodes.
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <functional>
#include <vector>

#include "arcloop/dx200/dx200_state.h"

namespace {

double MedianNsPerCall(int calls, const std::function<void(int)>& f) {
  std::vector<double> runs;
  for (int r = 0; r < 9; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < calls; ++i) f(i);
    const auto t1 = std::chrono::steady_clock::now();
    runs.push_back(std::chrono::duration<double, std::nano>(t1 - t0).count() / calls);
  }
  std::sort(runs.begin(), runs.end());
  return runs[runs.size() / 2];
}

}  // namespace

int main() {
  std::vector<std::array<std::uint8_t, arcloop::Dx200StateLayout::kBytes>> packets(64);
  for (std::size_t k = 0; k < packets.size(); ++k)
    for (std::size_t b = 0; b < packets[k].size(); ++b) packets[k][b] = static_cast<std::uint8_t>(k * 31 + b * 7);
  arcloop::Dx200State state;
  volatile std::int64_t sink = 0;  // keeps the loops from being optimised away
  const int calls = 100000;
  const double decode = MedianNsPerCall(calls, [&](int i) {
    const auto& p = packets[i & 63];
    arcloop::DecodeDx200State(p.data(), p.size(), &state);
    sink += state.job_line;
  });
  std::array<std::int32_t, 34> words{};
  const double copy = MedianNsPerCall(calls, [&](int i) {
    const auto& p = packets[i & 63];
    std::memcpy(words.data(), p.data(), p.size());
    sink += words[18];
  });
  std::printf("dx200_state decode: %.1f ns/packet (baseline memcpy of 136 bytes: %.1f ns; ratio %.1f); "
              "at 250 Hz that is %.5f %% of one core\n", decode, copy, decode / copy, decode * 250 / 1e7);
  return 0;
}
