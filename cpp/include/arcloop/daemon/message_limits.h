#pragma once
// Size limits of what a peer may ask of the daemon (docs/protocol.md, docs/reliability.md): a query
// beyond them is answered with an error before it is parsed or solved, so no message makes the daemon
// allocate without bound (one 5-million-target speed/plan once took it from 93 MB to 1.7 GB).
#include <cstddef>
#include <string>

#include "arcloop/util/throw.h"

namespace arcloop::daemon {

/// Most segments a layer (daemon/layer's segment_lines) or a speed/plan request (dh_target) may have:
/// far above a real layer (48-50 segments; a DX200 job holds at most 9999 lines), low enough that a
/// request's work and memory stay small (a 100,000-segment solve takes milliseconds).
inline constexpr std::size_t kMaxSegments = 100000;

/// Most bytes of a query payload (JSON): 100,000 segments of three arrays of numbers fit with room.
inline constexpr std::size_t kMaxQueryBytes = 16u << 20;

/// Throws InvalidArgument naming `what` when `payload` is longer than kMaxQueryBytes.
inline void CheckQueryBytes(const std::string& payload, const char* what) {
  ARCLOOP_THROW_UNLESS(payload.size() <= kMaxQueryBytes, what, ": the request is ", payload.size(),
                       " bytes, more than the limit of ", kMaxQueryBytes, " bytes");
}

/// Throws InvalidArgument naming `what` when `n` is more than kMaxSegments.
inline void CheckSegmentCount(std::size_t n, const char* what) {
  ARCLOOP_THROW_UNLESS(n <= kMaxSegments, what, " has ", n, " segments, more than the limit of ", kMaxSegments);
}

}  // namespace arcloop::daemon
