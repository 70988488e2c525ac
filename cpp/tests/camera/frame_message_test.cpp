#include "arcloop/camera/frame_message.h"

#include <gtest/gtest.h>

#include <cstring>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

cv::Mat Ramp16(int rows, int cols) {
  cv::Mat m(rows, cols, CV_16UC1);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) m.at<std::uint16_t>(r, c) = static_cast<std::uint16_t>(r * 1000 + c * 7 + 1);
  return m;
}

TEST(FrameMessage, RoundTripUint16) {
  FrameHeader h;
  h.timestamp_ns = 1234567890123456789LL;
  h.frame_index = 42;
  h.job_line = 17;
  h.layer = 3;
  h.flags = kFrameFlagArcOn | kFrameFlagArcVisible;
  const cv::Mat px = Ramp16(240, 320);
  const std::string msg = EncodeFrameMessage(h, px);
  ASSERT_EQ(msg.size(), kFrameHeaderSize + 240u * 320u * 2u);
  // layout by hand: magic, little-endian width at offset 8, frame index at 24
  EXPECT_EQ(std::memcmp(msg.data(), "ALFR", 4), 0);
  EXPECT_EQ(static_cast<unsigned char>(msg[8]) | (static_cast<unsigned char>(msg[9]) << 8), 320);
  EXPECT_EQ(static_cast<unsigned char>(msg[24]), 42);
  FrameHeader out;
  cv::Mat view;
  ASSERT_EQ(DecodeFrameMessage(msg, &out, &view), FrameDecodeStatus::kOk);
  EXPECT_EQ(out.width, 320);
  EXPECT_EQ(out.height, 240);
  EXPECT_EQ(out.timestamp_ns, h.timestamp_ns);
  EXPECT_EQ(out.frame_index, 42u);
  EXPECT_EQ(out.job_line, 17);
  EXPECT_EQ(out.layer, 3);
  EXPECT_EQ(out.flags, h.flags);
  ASSERT_EQ(view.type(), CV_16UC1);
  EXPECT_EQ(cv::countNonZero(view != px), 0);
  // the view points into the message (no copy)
  EXPECT_EQ(reinterpret_cast<const char*>(view.data), msg.data() + kFrameHeaderSize);
}

TEST(FrameMessage, RoundTripUint8) {
  cv::Mat px(5, 7, CV_8UC1, cv::Scalar(200));
  const std::string msg = EncodeFrameMessage(FrameHeader{}, px);
  FrameHeader out;
  cv::Mat view;
  ASSERT_EQ(DecodeFrameMessage(msg, &out, &view), FrameDecodeStatus::kOk);
  EXPECT_EQ(out.dtype, kFrameDtypeUint8);
  EXPECT_EQ(view.at<std::uint8_t>(4, 6), 200);
}

TEST(FrameMessage, RejectsMalformed) {
  const std::string good = EncodeFrameMessage(FrameHeader{}, Ramp16(4, 4));
  FrameHeader h;
  cv::Mat v;
  EXPECT_EQ(DecodeFrameMessage(good.substr(0, 39), &h, &v), FrameDecodeStatus::kTooShort);
  EXPECT_EQ(DecodeFrameMessage(good.substr(0, good.size() - 1), &h, &v), FrameDecodeStatus::kSizeMismatch);
  std::string bad = good;
  bad[0] = 'X';
  EXPECT_EQ(DecodeFrameMessage(bad, &h, &v), FrameDecodeStatus::kBadMagic);
  bad = good;
  bad[4] = 9;
  EXPECT_EQ(DecodeFrameMessage(bad, &h, &v), FrameDecodeStatus::kBadVersion);
  bad = good;
  bad[12] = 7;
  EXPECT_EQ(DecodeFrameMessage(bad, &h, &v), FrameDecodeStatus::kBadDtype);
  EXPECT_THROW(EncodeFrameMessage(FrameHeader{}, cv::Mat(2, 2, CV_32FC1)), InvalidArgument);
}

TEST(FrameMessage, EncodesIntoACallersBuffer) {
  FrameHeader h;
  h.frame_index = 7;
  h.layer = 2;
  const cv::Mat full = Ramp16(6, 9);
  const cv::Mat roi = full(cv::Rect(2, 1, 5, 4));  // rows not contiguous in memory
  ASSERT_FALSE(roi.isContinuous());
  ASSERT_EQ(FrameMessageSize(roi), kFrameHeaderSize + 5u * 4u * 2u);
  std::string buf(FrameMessageSize(roi), '\x55');
  EncodeFrameMessage(h, roi, buf.data(), buf.size());
  EXPECT_EQ(buf, EncodeFrameMessage(h, roi.clone()));
  FrameHeader out;
  cv::Mat view;
  ASSERT_EQ(DecodeFrameMessage(buf, &out, &view), FrameDecodeStatus::kOk);
  EXPECT_EQ(out.width, 5);
  EXPECT_EQ(out.height, 4);
  EXPECT_EQ(cv::countNonZero(view != roi), 0);
  EXPECT_THROW(EncodeFrameMessage(h, roi, buf.data(), buf.size() - 1), InvalidArgument);
  EXPECT_THROW(FrameMessageSize(cv::Mat(0, 3, CV_8UC1)), InvalidArgument);
  EXPECT_THROW(FrameMessageSize(cv::Mat(2, 2, CV_16SC1)), InvalidArgument);
}

}  // namespace
}  // namespace arcloop
