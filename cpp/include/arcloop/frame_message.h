#pragma once
// The camera frame message on arcloop/<cell>/camera/frame: a 40-byte little-endian header
// and the pixels, row-major, no padding. The one definition of the layout; Python's
// arcloop.frames packs and unpacks the same bytes (tested against this code).
//
//   off size field
//     0    4  magic "ALFR"
//     4    2  version (1)
//     6    2  pixel type: 1 = uint8, 2 = uint16 (raw counts)
//     8    4  width (px)
//    12    4  height (px)
//    16    8  frame index (uint64)
//    24    8  capture time (int64 ns) in the clock of the joint states it is fused with
//    32    4  job line when known (int32, -1 unknown); the twin fills it, a camera does not
//    36    4  flags (uint32): bit 0 = the twin had the arc on (ground truth, not used by the daemon)
#include <cstddef>
#include <cstdint>

#include <opencv2/core.hpp>

namespace arcloop {

struct FrameHeader {
  static constexpr std::size_t kBytes = 40;
  static constexpr std::uint16_t kVersion = 1;
  std::uint16_t pixel_type{2};  ///< 1 uint8, 2 uint16
  std::uint32_t width{0};       ///< px
  std::uint32_t height{0};      ///< px
  std::uint64_t index{0};
  std::int64_t t_ns{0};         ///< capture time (ns)
  std::int32_t job_line{-1};
  std::uint32_t flags{0};
};

enum class FrameDecodeStatus { kOk, kTooShort, kBadMagic, kBadVersion, kBadPixelType, kSizeMismatch, kTooLarge };
const char* ToString(FrameDecodeStatus status);

/// Decodes a message without copying: *pixels wraps the payload's bytes (valid while `data`
/// is). Real-time safe: no allocation, no throw. Frames larger than max_width x max_height
/// are refused (kTooLarge).
FrameDecodeStatus DecodeFrameMessage(const std::uint8_t* data, std::size_t size, FrameHeader* header, cv::Mat* pixels,
                                     int max_width = 1280, int max_height = 1024) noexcept;

/// Encodes a CV_8UC1 or CV_16UC1 image with its header fields (width, height and pixel type
/// are taken from the image). Throws InvalidArgument for another image type.
std::string EncodeFrameMessage(const cv::Mat& image, const FrameHeader& header);

}  // namespace arcloop
