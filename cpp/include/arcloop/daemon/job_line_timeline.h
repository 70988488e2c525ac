#pragma once
// Which segment a frame was taken in: the controller's job line over time (JobLineTimeline, fed by
// the state stream) and the job line that drives each segment of the armed layer (SegmentLines,
// from the layer spec's segment_lines). A frame at time t falls in segment
// SegmentLines::SegmentOf(JobLineTimeline::LineAt(t)): a job line holds from the state packet that
// first reports it until the next packet.
// Time: seconds on the clock the joint states are fused in (LayerMonitorOptions::clock). Job lines
// as the controller counts them (NOP = line 0).
#include <atomic>
#include <cstdint>
#include <memory>
#include <vector>

namespace arcloop::daemon {

/// The job line that drives each segment of one layer.
class SegmentLines {
 public:
  static constexpr int kMaxLine = 99999;  ///< largest job line accepted

  /// Copyable and movable. Default: no segments (every line maps to -1).
  SegmentLines() = default;
  /// line_of_segment[k]: the job line that drives segment k, each in 0..kMaxLine (throws
  /// InvalidArgument naming k otherwise). When two segments name one line the later one wins.
  explicit SegmentLines(const std::vector<int>& line_of_segment);

  /// Number of segments (the length of the list given, repeats included).
  int segments() const { return segments_; }
  /// Real time. The segment that `line` drives; -1 for a line that drives none (moves between
  /// segments, a negative line such as JobLineTimeline::kNoLine).
  int SegmentOf(int line) const {
    return line >= 0 && line < static_cast<int>(segment_of_line_.size()) ? segment_of_line_[line] : -1;
  }

 private:
  int segments_{0};
  std::vector<int> segment_of_line_;  // index: job line; -1 = not a welding segment
};

/// The job line the controller was running, over the last `capacity` state packets.
///
/// Threads: one writer (the state thread) and any number of readers (frame threads). Push() is
/// wait-free and LineAt() lock-free (a ring of atomics; a per-slot sequence number catches a slot
/// overwritten while it is read); neither allocates, so both may run on the per-frame path.
class JobLineTimeline {
 public:
  static constexpr int kNoLine = -1;            ///< no job running
  static constexpr int kDefaultCapacity = 2048;  ///< ~8 s of a 250 Hz state stream

  JobLineTimeline(const JobLineTimeline&) = delete;
  JobLineTimeline& operator=(const JobLineTimeline&) = delete;
  /// capacity: packets kept (>= 2; throws InvalidArgument otherwise).
  explicit JobLineTimeline(int capacity = kDefaultCapacity);

  /// Writer only, real time. From time t (s) on the controller runs `line` (kNoLine: no job runs).
  /// Samples come in the state stream's order, t not decreasing.
  void Push(double t, int line);
  /// Readers, real time. The line of the newest sample at or before t (s); kNoLine when there is no
  /// such sample in the ring (t before the oldest kept, or nothing pushed) or the writer overwrote
  /// the samples while they were read.
  int LineAt(double t) const;
  /// Readers, real time. The segment of `lines` running at time t (s), or -1.
  int SegmentAt(double t, const SegmentLines& lines) const { return lines.SegmentOf(LineAt(t)); }

  int capacity() const { return capacity_; }
  /// Samples pushed so far (the ring keeps the last capacity() of them).
  std::uint64_t pushed() const { return head_.load(std::memory_order_acquire); }

 private:
  struct Slot {
    std::atomic<std::uint64_t> seq{0};  // 2 * (index + 1) when sample `index` is complete, odd while written
    std::atomic<double> t{0.0};
    std::atomic<int> line{kNoLine};
  };
  int capacity_;
  std::unique_ptr<Slot[]> slots_;
  std::atomic<std::uint64_t> head_{0};
};

}  // namespace arcloop::daemon
