#include "arcloop/frame_message.h"

#include <cstring>
#include <string>

#include "arcloop/throw.h"

namespace arcloop {
namespace {
constexpr char kMagic[4] = {'A', 'L', 'F', 'R'};
template <typename T>
T Read(const std::uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof v);  // little-endian host (x86-64, aarch64)
  return v;
}
template <typename T>
void Write(std::string& s, std::size_t off, T v) {
  std::memcpy(&s[off], &v, sizeof v);
}
}  // namespace

const char* ToString(FrameDecodeStatus status) {
  switch (status) {
    case FrameDecodeStatus::kOk: return "ok";
    case FrameDecodeStatus::kTooShort: return "too_short";
    case FrameDecodeStatus::kBadMagic: return "bad_magic";
    case FrameDecodeStatus::kBadVersion: return "bad_version";
    case FrameDecodeStatus::kBadPixelType: return "bad_pixel_type";
    case FrameDecodeStatus::kSizeMismatch: return "size_mismatch";
    case FrameDecodeStatus::kTooLarge: return "too_large";
  }
  return "?";
}

FrameDecodeStatus DecodeFrameMessage(const std::uint8_t* data, std::size_t size, FrameHeader* header, cv::Mat* pixels,
                                     int max_width, int max_height) noexcept {
  if (size < FrameHeader::kBytes) return FrameDecodeStatus::kTooShort;
  if (std::memcmp(data, kMagic, 4) != 0) return FrameDecodeStatus::kBadMagic;
  if (Read<std::uint16_t>(data + 4) != FrameHeader::kVersion) return FrameDecodeStatus::kBadVersion;
  FrameHeader h;
  h.pixel_type = Read<std::uint16_t>(data + 6);
  if (h.pixel_type != 1 && h.pixel_type != 2) return FrameDecodeStatus::kBadPixelType;
  h.width = Read<std::uint32_t>(data + 8);
  h.height = Read<std::uint32_t>(data + 12);
  if (h.width == 0 || h.height == 0 || h.width > static_cast<std::uint32_t>(max_width) ||
      h.height > static_cast<std::uint32_t>(max_height))
    return FrameDecodeStatus::kTooLarge;
  h.index = Read<std::uint64_t>(data + 16);
  h.t_ns = Read<std::int64_t>(data + 24);
  h.job_line = Read<std::int32_t>(data + 32);
  h.flags = Read<std::uint32_t>(data + 36);
  const std::size_t bytes = static_cast<std::size_t>(h.width) * h.height * h.pixel_type;
  if (size != FrameHeader::kBytes + bytes) return FrameDecodeStatus::kSizeMismatch;
  *header = h;
  *pixels = cv::Mat(static_cast<int>(h.height), static_cast<int>(h.width), h.pixel_type == 1 ? CV_8UC1 : CV_16UC1,
                    const_cast<std::uint8_t*>(data + FrameHeader::kBytes));
  return FrameDecodeStatus::kOk;
}

std::string EncodeFrameMessage(const cv::Mat& image, const FrameHeader& header) {
  ARCLOOP_THROW_UNLESS(image.type() == CV_8UC1 || image.type() == CV_16UC1,
                       "frame message: the image must be CV_8UC1 or CV_16UC1");
  const int bpp = image.type() == CV_8UC1 ? 1 : 2;
  const std::size_t row = static_cast<std::size_t>(image.cols) * bpp;
  std::string s(FrameHeader::kBytes + row * image.rows, '\0');
  std::memcpy(&s[0], kMagic, 4);
  Write<std::uint16_t>(s, 4, FrameHeader::kVersion);
  Write<std::uint16_t>(s, 6, static_cast<std::uint16_t>(bpp));
  Write<std::uint32_t>(s, 8, static_cast<std::uint32_t>(image.cols));
  Write<std::uint32_t>(s, 12, static_cast<std::uint32_t>(image.rows));
  Write<std::uint64_t>(s, 16, header.index);
  Write<std::int64_t>(s, 24, header.t_ns);
  Write<std::int32_t>(s, 32, header.job_line);
  Write<std::uint32_t>(s, 36, header.flags);
  for (int r = 0; r < image.rows; ++r) std::memcpy(&s[FrameHeader::kBytes + r * row], image.ptr(r), row);
  return s;
}

}  // namespace arcloop
