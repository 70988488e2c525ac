// JointStateBuffer: interpolation, edge cases, and a concurrent writer against readers.
#include "arcloop/dx200/joint_state_buffer.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <random>
#include <thread>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

CellJoints Ramp(double t) {
  CellJoints q;
  for (int j = 0; j < kCellJointCount; ++j) q[j] = (j + 1) * 0.01 * t - 0.5 * j;
  return q;
}

TEST(JointStateBuffer, InterpolatesLinearly) {
  JointStateBuffer buf(16);
  CellJoints q;
  EXPECT_EQ(buf.Interpolate(0.0, &q), JointInterpolationStatus::kEmpty);
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(buf.Push(0.004 * i, Ramp(0.004 * i)));
  ASSERT_EQ(buf.Interpolate(0.0123, &q), JointInterpolationStatus::kOk);
  EXPECT_LT((q - Ramp(0.0123)).norm(), 1e-12);
  ASSERT_EQ(buf.Interpolate(0.008, &q), JointInterpolationStatus::kOk);  // on a sample
  EXPECT_LT((q - Ramp(0.008)).norm(), 1e-12);
  EXPECT_EQ(buf.Interpolate(0.0361, &q), JointInterpolationStatus::kTooNew);  // after the newest (0.036)
  EXPECT_EQ(buf.Interpolate(-0.001, &q), JointInterpolationStatus::kTooOld);
}

TEST(JointStateBuffer, EdgesHoldGapAndWraparound) {
  JointStateBuffer buf(8);
  CellJoints q;
  for (int i = 0; i < 20; ++i) ASSERT_TRUE(buf.Push(0.01 * i, Ramp(0.01 * i)));
  EXPECT_EQ(buf.pushed(), 20u);
  // Samples 13..19 are kept (capacity - 1 readable).
  EXPECT_EQ(buf.Interpolate(0.05, &q), JointInterpolationStatus::kTooOld);
  ASSERT_EQ(buf.Interpolate(0.135, &q), JointInterpolationStatus::kOk);
  EXPECT_LT((q - Ramp(0.135)).norm(), 1e-12);
  EXPECT_EQ(buf.Interpolate(0.195, &q), JointInterpolationStatus::kTooNew);
  ASSERT_EQ(buf.Interpolate(0.195, &q, 0.1, 0.01), JointInterpolationStatus::kOk);  // held
  EXPECT_LT((q - Ramp(0.19)).norm(), 1e-12);
  // A dropout of the state stream: no interpolation across it.
  ASSERT_TRUE(buf.Push(0.5, Ramp(0.5)));
  EXPECT_EQ(buf.Interpolate(0.3, &q), JointInterpolationStatus::kGap);
  EXPECT_EQ(buf.Interpolate(0.3, &q, 0.5), JointInterpolationStatus::kOk);
  // Out-of-order and non-finite samples are dropped.
  EXPECT_FALSE(buf.Push(0.4, Ramp(0.4)));
  CellJoints bad = Ramp(0.6);
  bad[3] = NAN;
  EXPECT_FALSE(buf.Push(0.6, bad));
  EXPECT_EQ(buf.dropped(), 2u);
  EXPECT_THROW(JointStateBuffer(1), InvalidArgument);
}

TEST(JointStateBuffer, ConcurrentReadersNeverSeeTornSamples) {
  // The writer pushes a known trajectory as fast as it can (wrapping the 64-slot ring thousands
  // of times); the reader interpolates recent times and checks every result against it.
  JointStateBuffer buf(64);
  std::atomic<bool> stop{false};
  std::atomic<long> checked{0}, bad{0};
  std::thread writer([&] {
    for (long i = 0; !stop; ++i) buf.Push(1e-4 * i, Ramp(1e-4 * i));
  });
  std::thread reader([&] {
    std::mt19937 rng(5);
    CellJoints q;
    const auto t_end = std::chrono::steady_clock::now() + std::chrono::seconds(3);
    while (checked < 20000 && std::chrono::steady_clock::now() < t_end) {
      const std::uint64_t n = buf.pushed();
      if (n < 10) continue;
      const double t_new = 1e-4 * (n - 1);
      const double t = t_new - std::uniform_real_distribution<double>(0.0, 4e-3)(rng);
      if (buf.Interpolate(t, &q, 0.01) == JointInterpolationStatus::kOk) {
        ++checked;
        if ((q - Ramp(t)).cwiseAbs().maxCoeff() > 1e-9) ++bad;
      }
    }
    stop = true;
  });
  reader.join();
  writer.join();
  EXPECT_GT(checked.load(), 100);
  EXPECT_GT(buf.pushed(), 1000u);
  EXPECT_EQ(bad.load(), 0);
}

}  // namespace
}  // namespace arcloop
