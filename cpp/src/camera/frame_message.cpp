#include "arcloop/camera/frame_message.h"

#include <cstring>

#include "arcloop/util/throw.h"

namespace arcloop {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "frame messages are little-endian; add byte swaps");

namespace {
template <typename T>
T Read(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}
template <typename T>
void Write(char* p, T v) {
  std::memcpy(p, &v, sizeof(T));
}
}  // namespace

const char* ToString(FrameDecodeStatus status) {
  switch (status) {
    case FrameDecodeStatus::kOk: return "ok";
    case FrameDecodeStatus::kTooShort: return "shorter than the header";
    case FrameDecodeStatus::kBadMagic: return "bad magic";
    case FrameDecodeStatus::kBadVersion: return "unknown version";
    case FrameDecodeStatus::kBadHeaderSize: return "bad header size";
    case FrameDecodeStatus::kBadDtype: return "unknown dtype";
    case FrameDecodeStatus::kSizeMismatch: return "size does not match width x height";
  }
  return "unknown";
}

FrameDecodeStatus DecodeFrameMessage(std::string_view message, FrameHeader* header, cv::Mat* pixels) {
  if (message.size() < kFrameHeaderSize) return FrameDecodeStatus::kTooShort;
  const char* p = message.data();
  if (std::memcmp(p, kFrameMagic, 4) != 0) return FrameDecodeStatus::kBadMagic;
  FrameHeader h;
  h.version = Read<std::uint16_t>(p + 4);
  if (h.version != kFrameVersion) return FrameDecodeStatus::kBadVersion;
  h.header_size = Read<std::uint16_t>(p + 6);
  if (h.header_size < kFrameHeaderSize) return FrameDecodeStatus::kBadHeaderSize;
  h.width = Read<std::uint16_t>(p + 8);
  h.height = Read<std::uint16_t>(p + 10);
  h.dtype = Read<std::uint8_t>(p + 12);
  h.flags = Read<std::uint8_t>(p + 13);
  h.timestamp_ns = Read<std::int64_t>(p + 16);
  h.frame_index = Read<std::uint64_t>(p + 24);
  h.job_line = Read<std::int32_t>(p + 32);
  h.layer = Read<std::int32_t>(p + 36);
  int type = 0;
  std::size_t bytes = 0;
  if (h.dtype == kFrameDtypeUint16) {
    type = CV_16UC1;
    bytes = 2;
  } else if (h.dtype == kFrameDtypeUint8) {
    type = CV_8UC1;
    bytes = 1;
  } else {
    return FrameDecodeStatus::kBadDtype;
  }
  const std::size_t need = h.header_size + static_cast<std::size_t>(h.width) * h.height * bytes;
  if (message.size() != need || h.width == 0 || h.height == 0) return FrameDecodeStatus::kSizeMismatch;
  *header = h;
  // cv::Mat over external data: no allocation, no copy.
  *pixels = cv::Mat(h.height, h.width, type, const_cast<char*>(p + h.header_size));
  return FrameDecodeStatus::kOk;
}

std::size_t FrameMessageSize(const cv::Mat& pixels) {
  ARCLOOP_THROW_UNLESS(pixels.type() == CV_16UC1 || pixels.type() == CV_8UC1,
                       "EncodeFrameMessage: pixels must be CV_16UC1 or CV_8UC1, got type ", pixels.type());
  ARCLOOP_THROW_UNLESS(pixels.cols >= 1 && pixels.cols <= 65535 && pixels.rows >= 1 && pixels.rows <= 65535,
                       "EncodeFrameMessage: size out of range: ", pixels.cols, "x", pixels.rows);
  return kFrameHeaderSize + static_cast<std::size_t>(pixels.cols) * pixels.rows * pixels.elemSize();
}

void WriteFrameHeader(const FrameHeader& header, char* p) {
  std::memcpy(p, kFrameMagic, 4);
  Write<std::uint16_t>(p + 4, kFrameVersion);
  Write<std::uint16_t>(p + 6, static_cast<std::uint16_t>(kFrameHeaderSize));
  Write<std::uint16_t>(p + 8, header.width);
  Write<std::uint16_t>(p + 10, header.height);
  Write<std::uint8_t>(p + 12, header.dtype);
  Write<std::uint8_t>(p + 13, header.flags);
  Write<std::uint16_t>(p + 14, 0);
  Write<std::int64_t>(p + 16, header.timestamp_ns);
  Write<std::uint64_t>(p + 24, header.frame_index);
  Write<std::int32_t>(p + 32, header.job_line);
  Write<std::int32_t>(p + 36, header.layer);
}

void EncodeFrameMessage(const FrameHeader& header, const cv::Mat& pixels, char* p, std::size_t size) {
  ARCLOOP_THROW_UNLESS(size == FrameMessageSize(pixels), "EncodeFrameMessage: buffer of ", size,
                       " bytes, the message needs ", FrameMessageSize(pixels));
  const std::size_t row = static_cast<std::size_t>(pixels.cols) * pixels.elemSize();
  FrameHeader h = header;
  h.width = static_cast<std::uint16_t>(pixels.cols);
  h.height = static_cast<std::uint16_t>(pixels.rows);
  h.dtype = pixels.type() == CV_16UC1 ? kFrameDtypeUint16 : kFrameDtypeUint8;
  WriteFrameHeader(h, p);
  if (pixels.isContinuous()) {
    std::memcpy(p + kFrameHeaderSize, pixels.data, row * pixels.rows);
  } else {
    for (int r = 0; r < pixels.rows; ++r) std::memcpy(p + kFrameHeaderSize + r * row, pixels.ptr(r), row);
  }
}

std::string EncodeFrameMessage(const FrameHeader& header, const cv::Mat& pixels) {
  std::string out(FrameMessageSize(pixels), '\0');
  EncodeFrameMessage(header, pixels, out.data(), out.size());
  return out;
}

}  // namespace arcloop
