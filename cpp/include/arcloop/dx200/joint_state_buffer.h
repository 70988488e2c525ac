#pragma once
// JointStateBuffer: the last few hundred joint states of the cell, so a camera frame can be
// paired with the joints interpolated to the frame's timestamp.
//
// Layout of CellJoints (rad): [0..5] MA2010 joints 1-6, [6..11] MA1440 joints 1-6,
// [12..13] D500B tilt, turntable (the order of the DX200 state stream, docs/dx200.md).
// Time: seconds on one host clock shared by the state stream and the camera (the daemon stamps
// both on arrival, or maps the controller clock onto it).
//
// Concurrency: one writer (the state-stream thread) and any number of readers (frame threads).
// Push() is wait-free; Interpolate() is lock-free (a per-slot sequence lock, every value an
// atomic, bounded retries): neither allocates nor blocks, so both may run on the frame path.
#include <Eigen/Core>

#include <atomic>
#include <cstdint>
#include <memory>

namespace arcloop {

constexpr int kCellJointCount = 14;
using CellJoints = Eigen::Matrix<double, kCellJointCount, 1>;

enum class JointInterpolationStatus {
  kOk,        ///< *q interpolated between two samples (or held within max_hold of the newest)
  kEmpty,     ///< no sample yet
  kTooOld,    ///< t is before the oldest sample still in the buffer
  kTooNew,    ///< t is after the newest sample by more than max_hold
  kGap,       ///< the two samples around t are more than max_gap apart (stream dropout)
  kContended, ///< the writer overwrote the samples while they were read, retries exhausted
};
const char* ToString(JointInterpolationStatus status);

class JointStateBuffer {
 public:
  JointStateBuffer(const JointStateBuffer&) = delete;
  JointStateBuffer& operator=(const JointStateBuffer&) = delete;

  /// capacity: samples kept (>= 2; 512 = 2 s of a 250 Hz stream). Throws InvalidArgument.
  explicit JointStateBuffer(int capacity = 512);

  /// Writer only. Appends the joints at time t (s). A sample not newer than the last one, or with
  /// non-finite values, is dropped and counted (returns false).
  bool Push(double t, const CellJoints& q);

  /// Readers. Joints at time t (s): linear interpolation between the samples around t, or the
  /// newest sample when t is at most max_hold (s) after it. max_gap (s): largest sample spacing
  /// interpolated across.
  JointInterpolationStatus Interpolate(double t, CellJoints* q, double max_gap = 0.1, double max_hold = 0.0) const;

  int capacity() const { return capacity_; }
  /// Samples pushed so far (the buffer keeps the last capacity() of them).
  std::uint64_t pushed() const { return head_.load(std::memory_order_acquire); }
  std::uint64_t dropped() const { return dropped_.load(std::memory_order_relaxed); }

 private:
  struct Slot {
    std::atomic<std::uint64_t> seq{0};  // 2 * (index + 1) when sample `index` is complete, odd while written
    std::atomic<double> t{0.0};
    std::atomic<double> q[kCellJointCount];
  };
  // Reads sample `index` into (t, q); false if it was overwritten (or being written).
  bool Read(std::uint64_t index, double* t, CellJoints* q) const;

  int capacity_;
  std::unique_ptr<Slot[]> slots_;
  std::atomic<std::uint64_t> head_{0};
  std::atomic<std::uint64_t> dropped_{0};
  double last_t_ = 0.0;  // writer only
};

}  // namespace arcloop
