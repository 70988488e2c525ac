#pragma once
// A bounded single-producer/single-consumer queue of camera frames with preallocated
// slots: the camera thread copies a frame into a free slot (no allocation once the slots
// have the frame's size and type), the processing thread takes the oldest. When every
// slot is full the policy decides which frame is dropped, and the drop is counted.
#include <opencv2/core.hpp>

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <vector>

namespace arcloop::daemon {

/// One camera frame with its time stamp and what it was tagged with.
struct Frame {
  cv::Mat image;         ///< 8- or 16-bit, one channel
  double t_s{0.0};       ///< capture time (s) in the clock of the joint states it is fused with
  std::int64_t index{0}; ///< frame counter of the source
  double arrival_s{0.0}; ///< host steady-clock time the frame entered the queue (s), for latency
};

enum class DropPolicy {
  kDropNewest,  ///< process every frame in order; a full queue refuses the new frame
  kLatestOnly,  ///< the consumer takes the newest frame and skips the backlog (lowest latency)
};

class FrameQueue {
 public:
  explicit FrameQueue(int capacity, DropPolicy policy = DropPolicy::kDropNewest);
  FrameQueue(const FrameQueue&) = delete;
  FrameQueue& operator=(const FrameQueue&) = delete;

  /// Producer: copies `image` into a slot. False when the frame was dropped (counted). With
  /// `wait_s` > 0 a full queue first waits up to that long (wall s) for the consumer to free a slot:
  /// for a source whose frames can wait (the twin's camera over Zenoh, whose clock then stands still:
  /// backpressure instead of a drop); a camera on a wire never waits (0, the default).
  bool Push(const cv::Mat& image, double t_s, std::int64_t index, double wait_s = 0.0);
  /// Wakes a consumer blocked in WaitFront.
  void Notify();
  /// Consumer: like Front, waiting up to timeout_s for a frame.
  const Frame* WaitFront(double timeout_s);
  /// Consumer: the oldest frame, or nullptr when empty. Valid until the next Pop()/Release().
  const Frame* Front();
  /// Consumer: releases the frame returned by Front().
  void Release();

  long pushed() const { return pushed_.load(); }
  long dropped() const { return dropped_.load(); }
  /// Pushes that found the queue full and waited for a slot (Push's wait_s), dropped or not.
  long waited() const { return waited_.load(); }
  int size() const;
  int capacity() const { return static_cast<int>(slots_.size()); }

 private:
  std::vector<Frame> slots_;
  DropPolicy policy_;
  // head_: next slot to read; tail_: next slot to write (monotonic counters).
  std::atomic<std::uint64_t> head_{0};
  std::atomic<std::uint64_t> tail_{0};
  std::atomic<long> pushed_{0};
  std::atomic<long> dropped_{0};
  std::atomic<long> waited_{0};
  // Only to sleep while empty: the producer notifies without holding it long (try-lock).
  std::mutex wait_mu_;
  std::condition_variable wait_cv_;
  // Only for a producer waiting for a free slot (Push's wait_s); Release notifies while one waits.
  std::atomic<int> space_waiters_{0};
  std::mutex space_mu_;
  std::condition_variable space_cv_;
};

}  // namespace arcloop::daemon
