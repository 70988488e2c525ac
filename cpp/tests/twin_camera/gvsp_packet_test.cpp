#include "arcloop/twin_camera/gvsp_packet.h"

#include <gtest/gtest.h>

#include <array>
#include <cstdint>

namespace arcloop::twin_camera {
namespace {

// The byte layouts written out by hand from GigE Vision 1.2 section 20 (standard ID mode, big-endian).

TEST(GvspPacket, ImageLeaderBytes) {
  std::array<std::uint8_t, kGvspLeaderSize> b{};
  WriteGvspImageLeader(b.data(), 0x1234, 0x0102030405060708ull, kPixelFormatMono16, 320, 240, 5, 7);
  const std::array<std::uint8_t, kGvspLeaderSize> want = {
      0x00, 0x00, 0x12, 0x34, 0x01, 0x00, 0x00, 0x00,  // status, block id, format 1 (leader), packet id 0
      0x00, 0x00, 0x00, 0x01,                          // reserved, payload type image
      0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08,  // timestamp high, low
      0x01, 0x10, 0x00, 0x07,                          // Mono16
      0x00, 0x00, 0x01, 0x40, 0x00, 0x00, 0x00, 0xf0,  // 320 x 240
      0x00, 0x00, 0x00, 0x05, 0x00, 0x00, 0x00, 0x07,  // offsets 5, 7
      0x00, 0x00, 0x00, 0x00};                         // padding
  EXPECT_EQ(b, want);
}

TEST(GvspPacket, PayloadHeaderBytes) {
  std::array<std::uint8_t, kGvspHeaderSize> b{};
  WriteGvspPayloadHeader(b.data(), 0xfffe, 0x00abcdef);
  const std::array<std::uint8_t, kGvspHeaderSize> want = {0x00, 0x00, 0xff, 0xfe, 0x03, 0xab, 0xcd, 0xef};
  EXPECT_EQ(b, want);
}

TEST(GvspPacket, TrailerBytesAndPacketIdIs24Bits) {
  std::array<std::uint8_t, kGvspTrailerSize> b{};
  WriteGvspImageTrailer(b.data(), 1, 0x01000111, 240);  // bit 24 of the id does not leak into the format
  const std::array<std::uint8_t, kGvspTrailerSize> want = {0x00, 0x00, 0x00, 0x01, 0x02, 0x00, 0x01, 0x11,
                                                           0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0xf0};
  EXPECT_EQ(b, want);
}

TEST(GvspPacket, DataPerPacketCountsIpUdpAndGvspHeaders) {
  EXPECT_EQ(GvspDataPerPacket(1400), 1400u - 36u);
  EXPECT_EQ(GvspDataPerPacket(36), 0u);
  EXPECT_EQ(GvspDataPerPacket(10), 0u);
}

}  // namespace
}  // namespace arcloop::twin_camera
