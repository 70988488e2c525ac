// JointStateBuffer: see arcloop/joint_state_buffer.h.
#include "arcloop/dx200/joint_state_buffer.h"

#include <cmath>

#include "arcloop/util/throw.h"

namespace arcloop {

const char* ToString(JointInterpolationStatus status) {
  switch (status) {
    case JointInterpolationStatus::kOk: return "ok";
    case JointInterpolationStatus::kEmpty: return "empty";
    case JointInterpolationStatus::kTooOld: return "too_old";
    case JointInterpolationStatus::kTooNew: return "too_new";
    case JointInterpolationStatus::kGap: return "gap";
    case JointInterpolationStatus::kContended: return "contended";
  }
  return "?";
}

JointStateBuffer::JointStateBuffer(int capacity) : capacity_(capacity) {
  ARCLOOP_THROW_UNLESS(capacity >= 2 && capacity <= (1 << 22), "capacity: expected 2..4194304 samples, got ",
                       capacity);
  slots_.reset(new Slot[capacity]);
  for (int i = 0; i < capacity; ++i)
    for (auto& v : slots_[i].q) v.store(0.0, std::memory_order_relaxed);
}

bool JointStateBuffer::Push(double t, const CellJoints& q) {
  const std::uint64_t i = head_.load(std::memory_order_relaxed);
  if (!std::isfinite(t) || !q.allFinite() || (i > 0 && !(t > last_t_))) {
    dropped_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  Slot& s = slots_[i % capacity_];
  s.seq.store(2 * i + 1, std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_release);
  s.t.store(t, std::memory_order_relaxed);
  for (int j = 0; j < kCellJointCount; ++j) s.q[j].store(q[j], std::memory_order_relaxed);
  s.seq.store(2 * (i + 1), std::memory_order_release);
  head_.store(i + 1, std::memory_order_release);
  last_t_ = t;
  return true;
}

bool JointStateBuffer::Read(std::uint64_t index, double* t, CellJoints* q) const {
  const Slot& s = slots_[index % capacity_];
  const std::uint64_t want = 2 * (index + 1);
  if (s.seq.load(std::memory_order_acquire) != want) return false;
  *t = s.t.load(std::memory_order_relaxed);
  if (q)
    for (int j = 0; j < kCellJointCount; ++j) (*q)[j] = s.q[j].load(std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_acquire);
  return s.seq.load(std::memory_order_relaxed) == want;
}

JointInterpolationStatus JointStateBuffer::Interpolate(double t, CellJoints* q, double max_gap,
                                                       double max_hold) const {
  for (int attempt = 0; attempt < 4; ++attempt) {
    const std::uint64_t head = head_.load(std::memory_order_acquire);
    if (head == 0) return JointInterpolationStatus::kEmpty;
    // Oldest index still safely readable: leave one slot of slack for the writer.
    const std::uint64_t span = static_cast<std::uint64_t>(capacity_ - 1);
    const std::uint64_t oldest = head > span ? head - span : 0;
    double t_hi = 0.0;
    std::uint64_t hi = head - 1;
    if (!Read(hi, &t_hi, nullptr)) continue;
    if (t >= t_hi) {
      if (t - t_hi > max_hold) return JointInterpolationStatus::kTooNew;
      CellJoints q_hi;
      if (!Read(hi, &t_hi, &q_hi)) continue;
      *q = q_hi;
      return JointInterpolationStatus::kOk;
    }
    // Walk back from the newest (a frame is usually recent: a few steps).
    bool torn = false;
    double t_lo = t_hi;
    std::uint64_t lo = hi;
    while (true) {
      if (lo == oldest) return JointInterpolationStatus::kTooOld;
      --lo;
      if (!Read(lo, &t_lo, nullptr)) {
        torn = true;
        break;
      }
      if (t_lo <= t) break;
      hi = lo;
      t_hi = t_lo;
    }
    if (torn) {
      // Overwritten under us: the sample we need is (nearly) gone.
      if (head_.load(std::memory_order_acquire) - lo >= span) return JointInterpolationStatus::kTooOld;
      continue;
    }
    if (t_hi - t_lo > max_gap) return JointInterpolationStatus::kGap;
    CellJoints q_lo, q_hi;
    double a = 0.0, b = 0.0;
    if (!Read(lo, &a, &q_lo) || !Read(hi, &b, &q_hi)) continue;
    const double w = (t - a) / (b - a);
    *q = q_lo + w * (q_hi - q_lo);
    return JointInterpolationStatus::kOk;
  }
  return JointInterpolationStatus::kContended;
}

}  // namespace arcloop
