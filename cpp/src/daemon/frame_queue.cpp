#include "arcloop/daemon/frame_queue.h"

#include <chrono>

#include "arcloop/util/throw.h"
#include "arcloop/daemon/steady_clock.h"

namespace arcloop::daemon {

FrameQueue::FrameQueue(int capacity, DropPolicy policy) : slots_(static_cast<size_t>(capacity)), policy_(policy) {
  ARCLOOP_THROW_UNLESS(capacity >= 2, "frame queue capacity must be >= 2, got ", capacity);
}

int FrameQueue::size() const { return static_cast<int>(tail_.load() - head_.load()); }

bool FrameQueue::Push(const cv::Mat& image, double t_s, std::int64_t index, double wait_s) {
  const std::uint64_t cap = slots_.size();
  std::uint64_t tail = tail_.load(std::memory_order_relaxed);
  // seq_cst on head_ and space_waiters_ here and in Release: neither side can miss the other's update
  const auto full = [&] { return tail - head_.load() >= cap - 1; };
  if (wait_s > 0.0 && full()) {
    waited_.fetch_add(1, std::memory_order_relaxed);
    space_waiters_.fetch_add(1);
    {
      std::unique_lock<std::mutex> lock(space_mu_);
      space_cv_.wait_for(lock, std::chrono::duration<double>(wait_s), [&] { return !full(); });
    }
    space_waiters_.fetch_sub(1);
  }
  // One slot is kept free so the consumer's current frame is never overwritten.
  if (full()) {
    // Full: only the consumer may move head_, so the new frame is the one dropped (under
    // kLatestOnly the consumer skips the backlog as soon as it looks).
    dropped_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  Frame& slot = slots_[tail % cap];
  image.copyTo(slot.image);  // reuses the slot's buffer when size and type match
  slot.t_s = t_s;
  slot.index = index;
  slot.arrival_s = SteadySeconds();
  tail_.store(tail + 1, std::memory_order_release);
  pushed_.fetch_add(1, std::memory_order_relaxed);
  Notify();
  return true;
}

const Frame* FrameQueue::Front() {
  std::uint64_t head = head_.load(std::memory_order_relaxed);
  const std::uint64_t tail = tail_.load(std::memory_order_acquire);
  if (head == tail) return nullptr;
  if (policy_ == DropPolicy::kLatestOnly && tail - head > 1) {
    // Behind: skip to the newest frame, counting what is skipped.
    dropped_.fetch_add(static_cast<long>(tail - head - 1), std::memory_order_relaxed);
    head = tail - 1;
    head_.store(head, std::memory_order_release);
  }
  return &slots_[head % slots_.size()];
}

void FrameQueue::Notify() {
  // Never block the producer: if the consumer holds the lock it is about to re-check anyway.
  std::unique_lock<std::mutex> lock(wait_mu_, std::try_to_lock);
  wait_cv_.notify_one();
}

const Frame* FrameQueue::WaitFront(double timeout_s) {
  if (const Frame* f = Front()) return f;
  std::unique_lock<std::mutex> lock(wait_mu_);
  wait_cv_.wait_for(lock, std::chrono::duration<double>(timeout_s),
                    [this] { return tail_.load(std::memory_order_acquire) != head_.load(std::memory_order_relaxed); });
  lock.unlock();
  return Front();
}

void FrameQueue::Release() {
  head_.fetch_add(1);
  if (space_waiters_.load() > 0) {
    // the lock orders this notify after the waiter's check of the head (no lost wake-up)
    std::lock_guard<std::mutex> lock(space_mu_);
    space_cv_.notify_one();
  }
}

}  // namespace arcloop::daemon
