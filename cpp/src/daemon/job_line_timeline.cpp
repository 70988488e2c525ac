// The job-line timeline and the layer's segment lines (see job_line_timeline.h).
#include "arcloop/daemon/job_line_timeline.h"

#include <algorithm>

#include "arcloop/util/throw.h"

namespace arcloop::daemon {

SegmentLines::SegmentLines(const std::vector<int>& line_of_segment)
    : segments_(static_cast<int>(line_of_segment.size())) {
  for (size_t k = 0; k < line_of_segment.size(); ++k) {
    const int line = line_of_segment[k];
    ARCLOOP_THROW_UNLESS(line >= 0 && line <= kMaxLine, "layer: segment_lines[", k, "]: job line ", line, " out of range 0..",
                         kMaxLine);
    if (static_cast<int>(segment_of_line_.size()) <= line) segment_of_line_.resize(line + 1, -1);
    segment_of_line_[line] = static_cast<int>(k);
  }
}

JobLineTimeline::JobLineTimeline(int capacity) : capacity_(capacity) {
  ARCLOOP_THROW_UNLESS(capacity >= 2, "job-line timeline: capacity must be >= 2, got ", capacity);
  slots_.reset(new Slot[static_cast<size_t>(capacity)]);
}

void JobLineTimeline::Push(double t, int line) {
  const std::uint64_t i = head_.load(std::memory_order_relaxed);
  Slot& s = slots_[i % static_cast<std::uint64_t>(capacity_)];
  s.seq.store(2 * i + 1, std::memory_order_release);  // odd: being written
  s.t.store(t, std::memory_order_relaxed);
  s.line.store(line, std::memory_order_relaxed);
  s.seq.store(2 * i + 2, std::memory_order_release);
  head_.store(i + 1, std::memory_order_release);
}

int JobLineTimeline::LineAt(double t) const {
  const std::uint64_t head = head_.load(std::memory_order_acquire);
  // The oldest slot may be the one the writer fills next: search the newest capacity - 1.
  const std::uint64_t n = std::min<std::uint64_t>(head, static_cast<std::uint64_t>(capacity_ - 1));
  for (std::uint64_t k = 1; k <= n; ++k) {
    const std::uint64_t i = head - k;
    const Slot& s = slots_[i % static_cast<std::uint64_t>(capacity_)];
    const std::uint64_t seq = s.seq.load(std::memory_order_acquire);
    const double ts = s.t.load(std::memory_order_relaxed);
    const int line = s.line.load(std::memory_order_relaxed);
    if (s.seq.load(std::memory_order_acquire) != seq || seq != 2 * i + 2) return kNoLine;  // overwritten
    if (ts <= t) return line;
  }
  return kNoLine;
}

}  // namespace arcloop::daemon
