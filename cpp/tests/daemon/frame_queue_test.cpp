// FrameQueue: order, drop counting under both policies, slot reuse; the folder camera source.
#include "arcloop/daemon/frame_queue.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "arcloop/daemon/camera_source.h"

namespace arcloop::daemon {
namespace {

cv::Mat Frame16(int value) { return cv::Mat(240, 320, CV_16UC1, cv::Scalar(value)); }

TEST(FrameQueue, KeepsOrderAndCountsDropsWhenFull) {
  FrameQueue q(4, DropPolicy::kDropNewest);
  for (int i = 0; i < 5; ++i) q.Push(Frame16(i), i * 0.1, i);
  EXPECT_EQ(q.pushed(), 3);  // one slot stays free for the consumer
  EXPECT_EQ(q.dropped(), 2);
  for (int i = 0; i < 3; ++i) {
    const Frame* f = q.Front();
    ASSERT_NE(f, nullptr);
    EXPECT_EQ(f->index, i);
    EXPECT_EQ(f->image.at<uint16_t>(10, 10), i);
    EXPECT_DOUBLE_EQ(f->t_s, i * 0.1);
    q.Release();
  }
  EXPECT_EQ(q.Front(), nullptr);
}

TEST(FrameQueue, LatestOnlySkipsTheBacklogAndCountsIt) {
  FrameQueue q(8, DropPolicy::kLatestOnly);
  for (int i = 0; i < 5; ++i) q.Push(Frame16(i), 0, i);
  const Frame* f = q.Front();
  ASSERT_NE(f, nullptr);
  EXPECT_EQ(f->index, 4);
  EXPECT_EQ(q.dropped(), 4);
  q.Release();
  EXPECT_EQ(q.Front(), nullptr);
}

TEST(FrameQueue, ReusesSlotBuffersForSameSizedFrames) {
  FrameQueue q(3);
  q.Push(Frame16(1), 0, 0);
  const uchar* data = q.Front()->image.data;
  q.Release();
  q.Push(Frame16(2), 0, 1);
  q.Release();  // consume slot 1 without looking
  q.Push(Frame16(3), 0, 2);
  q.Push(Frame16(4), 0, 3);  // wraps to slot 0
  q.Release();
  EXPECT_EQ(q.Front()->index, 3);
  EXPECT_EQ(q.Front()->image.data, data);
}

TEST(FrameQueue, AFullQueueWaitsForTheConsumerWhenTheSourceCanWait) {
  // the twin's camera over Zenoh: a full queue waits (the twin's clock stands still) instead of dropping
  FrameQueue q(4, DropPolicy::kDropNewest);
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(q.Push(Frame16(i), 0, i, 1.0));
  EXPECT_EQ(q.waited(), 0);
  const auto t0 = std::chrono::steady_clock::now();   // before the consumer starts: it releases >= 60 ms on
  std::thread consumer([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(60));
    q.Release();   // frame 0 done: one slot frees
  });
  EXPECT_TRUE(q.Push(Frame16(3), 0, 3, 2.0));
  const double waited_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  consumer.join();
  EXPECT_GE(waited_s, 0.05);
  EXPECT_LT(waited_s, 1.5);                 // woken by the release, not by the timeout
  EXPECT_EQ(q.waited(), 1);
  EXPECT_EQ(q.dropped(), 0);
  for (int i = 1; i <= 3; ++i) {
    ASSERT_NE(q.Front(), nullptr);
    EXPECT_EQ(q.Front()->index, i);
    q.Release();
  }
  // nobody consumes: the wait ends at its bound and the frame is dropped (counted), as without a wait
  for (int i = 4; i < 7; ++i) ASSERT_TRUE(q.Push(Frame16(i), 0, i));
  const auto t1 = std::chrono::steady_clock::now();
  EXPECT_FALSE(q.Push(Frame16(7), 0, 7, 0.05));
  EXPECT_GE(std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count(), 0.045);
  EXPECT_EQ(q.dropped(), 1);
  EXPECT_EQ(q.waited(), 2);
  EXPECT_FALSE(q.Push(Frame16(8), 0, 8));    // no wait asked: dropped at once
  EXPECT_EQ(q.waited(), 2);
}

TEST(FolderSource, PlaysFramesInNameOrderAndRejectsEmptyFolders) {
  const auto dir = std::filesystem::temp_directory_path() / ("arcloop_frames_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  for (int i = 0; i < 3; ++i) cv::imwrite((dir / ("f" + std::to_string(i) + ".png")).string(), Frame16(1000 * (i + 1)));
  FrameQueue q(8);
  {
    auto src = OpenFolderSource(dir.string(), 200.0, false, q);
    for (int i = 0; i < 200 && q.pushed() < 3; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    src->Stop();
    EXPECT_EQ(src->errors(), 0);
  }
  ASSERT_EQ(q.pushed(), 3);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(q.Front()->image.type(), CV_16UC1);
    EXPECT_EQ(q.Front()->image.at<uint16_t>(0, 0), 1000 * (i + 1));
    q.Release();
  }
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  EXPECT_THROW(OpenFolderSource(dir.string(), 10.0, false, q), std::runtime_error);
  std::filesystem::remove_all(dir);
  EXPECT_THROW(OpenVideoCaptureSource("/nonexistent/video.avi", q), std::runtime_error);
}

}  // namespace
}  // namespace arcloop::daemon
