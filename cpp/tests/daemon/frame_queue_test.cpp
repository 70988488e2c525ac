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
