#pragma once
// FrameMessage: the camera-frame message on arcloop/<cell>/camera/frame (a fixed 40-byte
// little-endian header + row-major pixels). The only definition of the layout: Python's
// arcloop.bus.frames encodes and decodes through the binding (cpp/src/python/frame_message_py.cpp).
//
// Layout (offset: field): 0 magic "ALFR"; 4 u16 version (1); 6 u16 header_size (40);
// 8 u16 width; 10 u16 height; 12 u8 dtype (1 uint16, 2 uint8); 13 u8 flags (bit 0 arc on,
// bit 1 arc visible); 14 u16 reserved; 16 i64 timestamp_ns; 24 u64 frame_index;
// 32 i32 job_line (-1 unknown); 36 i32 layer (-1 unknown); 40 pixels.
// Units: pixels; timestamp in ns of the sender's clock.
// Decoding is on the frame path: no throw, no allocation (the pixels are a view into the
// message); a status says what is wrong.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include <opencv2/core.hpp>

namespace arcloop {

inline constexpr char kFrameMagic[4] = {'A', 'L', 'F', 'R'};
inline constexpr std::uint16_t kFrameVersion = 1;
inline constexpr std::size_t kFrameHeaderSize = 40;
inline constexpr std::uint8_t kFrameDtypeUint16 = 1;
inline constexpr std::uint8_t kFrameDtypeUint8 = 2;
inline constexpr std::uint8_t kFrameFlagArcOn = 0x01;
inline constexpr std::uint8_t kFrameFlagArcVisible = 0x02;

struct FrameHeader {
  std::uint16_t version = kFrameVersion;
  std::uint16_t header_size = kFrameHeaderSize;
  std::uint16_t width = 0;       ///< pixels per row
  std::uint16_t height = 0;      ///< rows
  std::uint8_t dtype = kFrameDtypeUint16;
  std::uint8_t flags = 0;
  std::int64_t timestamp_ns = 0;  ///< exposure time (ns)
  std::uint64_t frame_index = 0;  ///< counts every frame taken (gaps = drops)
  std::int32_t job_line = -1;
  std::int32_t layer = -1;
};

enum class FrameDecodeStatus { kOk, kTooShort, kBadMagic, kBadVersion, kBadHeaderSize, kBadDtype, kSizeMismatch };

const char* ToString(FrameDecodeStatus status);

/// Real time: parses `message`; on kOk fills *header and points *pixels at the message's
/// pixel bytes (CV_16UC1 or CV_8UC1, height x width; valid while `message` lives).
/// Little-endian hosts only (checked at compile time in the .cpp).
FrameDecodeStatus DecodeFrameMessage(std::string_view message, FrameHeader* header, cv::Mat* pixels);

/// Not real time (allocates): header + pixels of a CV_16UC1 or CV_8UC1 image. The header's
/// width/height/dtype are taken from the image. Throws InvalidArgument on other types.
std::string EncodeFrameMessage(const FrameHeader& header, const cv::Mat& pixels);

/// The message size (bytes, header + pixels) of `pixels`. Throws InvalidArgument unless they are
/// CV_16UC1 or CV_8UC1 with 1..65535 rows and columns (what EncodeFrameMessage accepts).
std::size_t FrameMessageSize(const cv::Mat& pixels);

/// Real time: writes the kFrameHeaderSize header bytes of `header` (its width, height, dtype and flags as
/// given; version and header size the current ones) at `out`; the caller writes the pixels after it.
void WriteFrameHeader(const FrameHeader& header, char* out);

/// EncodeFrameMessage into a buffer the caller owns (no allocation), for callers that would
/// otherwise copy the string once more (the Python binding writes straight into a bytes object).
/// `size` must be FrameMessageSize(pixels); throws InvalidArgument otherwise.
void EncodeFrameMessage(const FrameHeader& header, const cv::Mat& pixels, char* out, std::size_t size);

}  // namespace arcloop
