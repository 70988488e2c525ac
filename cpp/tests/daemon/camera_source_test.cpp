// The VideoCapture camera sources (camera.source.kind device and gstreamer) with real frames from
// GStreamer's videotestsrc, checked pixel for pixel against the same frames written to a file by
// gst-launch-1.0 (an independent pipeline: GStreamer's own filesink, no OpenCV):
//   gstreamer: an OpenCV GStreamer pipeline string ending in appsink, 16-bit (GRAY16_LE) frames;
//   device:    a file path opened by VideoCapture's default backend (no V4L2 device exists on a
//              test machine: a .y4m file of videotestsrc's GRAY8 frames stands in for it, through the
//              same OpenVideoCaptureSource call the daemon makes for kind device).
// Needs Debian's OpenCV with GStreamer (cv::getBuildInformation(): "GStreamer: YES"), and the
// packages gstreamer1.0-plugins-base (videotestsrc, appsink) and gstreamer1.0-tools (gst-launch-1.0).
#include "arcloop/daemon/camera_source.h"

#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

#include "arcloop/daemon/steady_clock.h"
#include "../support/subprocess.h"

namespace arcloop::daemon {
namespace {

namespace fs = std::filesystem;
using arcloop::testing::Subprocess;

constexpr int kW = 320, kH = 240, kFrames = 12;

// videotestsrc's moving ball: every frame differs, so order and identity are checked too.
std::string TestSource(const char* format) {
  return "videotestsrc num-buffers=" + std::to_string(kFrames) + " pattern=ball ! video/x-raw,format=" + format +
         ",width=" + std::to_string(kW) + ",height=" + std::to_string(kH) + ",framerate=30/1";
}

// Runs gst-launch-1.0 `pipeline` to completion (at most 30 s).
::testing::AssertionResult GstLaunch(const std::string& pipeline) {
  std::vector<std::string> argv = {"gst-launch-1.0", "-q"};
  std::string token;
  for (char c : pipeline + " ") {
    if (c == ' ') {
      if (!token.empty()) argv.push_back(token);
      token.clear();
    } else {
      token.push_back(c);
    }
  }
  Subprocess p(argv);
  const int rc = p.Stop(0, 30.0);  // signal 0: only wait for it
  if (rc != 0) return ::testing::AssertionFailure() << "gst-launch-1.0 " << pipeline << " -> " << rc;
  return ::testing::AssertionSuccess();
}

// The reference frames: gst-launch-1.0 writes the raw frames back to back into a file.
std::vector<cv::Mat> ReferenceFrames(const fs::path& raw, int type) {
  std::ifstream in(raw, std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t frame_bytes = static_cast<size_t>(kW) * kH * CV_ELEM_SIZE(type);
  std::vector<cv::Mat> out;
  for (size_t off = 0; off + frame_bytes <= bytes.size(); off += frame_bytes) {
    cv::Mat m(kH, kW, type);
    std::memcpy(m.data, bytes.data() + off, frame_bytes);
    out.push_back(m);
  }
  return out;
}

std::vector<cv::Mat> Collect(FrameQueue& q, int n, double timeout_s, std::vector<double>* t_s = nullptr) {
  std::vector<cv::Mat> out;
  const double deadline = SteadySeconds() + timeout_s;
  while (static_cast<int>(out.size()) < n && SteadySeconds() < deadline) {
    if (const Frame* f = q.WaitFront(0.1)) {
      out.push_back(f->image.clone());
      if (t_s != nullptr) t_s->push_back(f->t_s);
      q.Release();
    }
  }
  return out;
}

class VideoCaptureSourceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_NE(cv::getBuildInformation().find("GStreamer:                   YES"), std::string::npos)
        << "this OpenCV has no GStreamer backend";
    ASSERT_EQ(std::system("command -v gst-launch-1.0 > /dev/null"), 0)
        << "gst-launch-1.0 is not on PATH (Debian package gstreamer1.0-tools)";
    dir_ = fs::temp_directory_path() / ("arcloop-videocapture-" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path dir_;
  FrameQueue queue_{64};
};

TEST_F(VideoCaptureSourceTest, GstreamerPipelineDeliversTheTestSourcesSixteenBitFrames) {
  const fs::path raw = dir_ / "ref16.raw";
  ASSERT_TRUE(GstLaunch(TestSource("GRAY16_LE") + " ! filesink location=" + raw.string()));
  const std::vector<cv::Mat> reference = ReferenceFrames(raw, CV_16UC1);
  ASSERT_EQ(reference.size(), static_cast<size_t>(kFrames));

  const double opened = SteadySeconds();
  auto source = OpenVideoCaptureSource(TestSource("GRAY16_LE") + " ! appsink", queue_);
  std::vector<double> t;
  const std::vector<cv::Mat> got = Collect(queue_, kFrames, 20.0, &t);
  ASSERT_EQ(got.size(), static_cast<size_t>(kFrames));
  for (int k = 0; k < kFrames; ++k) {
    ASSERT_EQ(got[k].type(), CV_16UC1) << "frame " << k;  // raw 16-bit counts, not converted to 8-bit BGR
    ASSERT_EQ(got[k].size(), cv::Size(kW, kH));
    EXPECT_EQ(cv::norm(got[k], reference[k], cv::NORM_INF), 0.0) << "frame " << k << " differs from gst-launch's";
    EXPECT_GE(t[k], opened);  // stamped on the host clock at arrival
    if (k > 0) {
      EXPECT_GE(t[k], t[k - 1]);
    }
  }
  EXPECT_GT(cv::norm(reference[0], reference[kFrames - 1], cv::NORM_INF), 0.0);  // the ball moved
  source->Stop();
  EXPECT_EQ(source->frames(), kFrames);
}

TEST_F(VideoCaptureSourceTest, DevicePathDeliversTheTestSourcesFrames) {
  const fs::path raw = dir_ / "ref8.raw";
  ASSERT_TRUE(GstLaunch(TestSource("GRAY8") + " ! filesink location=" + raw.string()));
  const std::vector<cv::Mat> reference = ReferenceFrames(raw, CV_8UC1);
  ASSERT_EQ(reference.size(), static_cast<size_t>(kFrames));
  // The same frames in a YUV4MPEG2 container (monochrome), which VideoCapture opens by path.
  const fs::path y4m = dir_ / "testsrc.y4m";
  {
    std::ofstream out(y4m, std::ios::binary);
    out << "YUV4MPEG2 W" << kW << " H" << kH << " F30:1 Ip A1:1 Cmono\n";
    for (const cv::Mat& m : reference) {
      out << "FRAME\n";
      out.write(reinterpret_cast<const char*>(m.data), static_cast<std::streamsize>(m.total()));
    }
  }
  auto source = OpenVideoCaptureSource(y4m.string(), queue_);
  const std::vector<cv::Mat> got = Collect(queue_, kFrames, 20.0);
  ASSERT_EQ(got.size(), static_cast<size_t>(kFrames));
  for (int k = 0; k < kFrames; ++k) {
    ASSERT_EQ(got[k].type(), CV_8UC1) << "frame " << k;  // one channel (the source greys a BGR decode)
    ASSERT_EQ(got[k].size(), cv::Size(kW, kH));
    EXPECT_LE(cv::norm(got[k], reference[k], cv::NORM_INF), 1.0) << "frame " << k;
  }
  source->Stop();
}

TEST_F(VideoCaptureSourceTest, ADeviceThatCannotBeOpenedIsNamed) {
  const std::string missing = (dir_ / "no-such-camera.y4m").string();
  try {
    OpenVideoCaptureSource(missing, queue_);
    FAIL() << "opened " << missing;
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace arcloop::daemon
