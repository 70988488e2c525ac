#include "arcloop/twin_camera/gvsp_packet.h"

namespace arcloop::twin_camera {

namespace {
void Put16(std::uint8_t* p, std::uint16_t v) {
  p[0] = static_cast<std::uint8_t>(v >> 8);
  p[1] = static_cast<std::uint8_t>(v);
}
void Put32(std::uint8_t* p, std::uint32_t v) {
  p[0] = static_cast<std::uint8_t>(v >> 24);
  p[1] = static_cast<std::uint8_t>(v >> 16);
  p[2] = static_cast<std::uint8_t>(v >> 8);
  p[3] = static_cast<std::uint8_t>(v);
}
void PutHeader(std::uint8_t* p, std::uint16_t block_id, std::uint8_t format, std::uint32_t packet_id) {
  Put16(p, 0);  // status: success
  Put16(p + 2, block_id);
  // EI bit (extended ID) clear: 16-bit block id, 24-bit packet id.
  Put32(p + 4, (static_cast<std::uint32_t>(format & 0x0f) << 24) | (packet_id & 0x00ffffffu));
}
}  // namespace

void WriteGvspImageLeader(std::uint8_t* out, std::uint16_t block_id, std::uint64_t timestamp_ticks,
                          std::uint32_t pixel_format, std::uint32_t width, std::uint32_t height,
                          std::uint32_t offset_x, std::uint32_t offset_y) {
  PutHeader(out, block_id, kGvspFormatLeader, 0);
  std::uint8_t* p = out + kGvspHeaderSize;
  Put16(p, 0);
  Put16(p + 2, kGvspPayloadTypeImage);
  Put32(p + 4, static_cast<std::uint32_t>(timestamp_ticks >> 32));
  Put32(p + 8, static_cast<std::uint32_t>(timestamp_ticks));
  Put32(p + 12, pixel_format);
  Put32(p + 16, width);
  Put32(p + 20, height);
  Put32(p + 24, offset_x);
  Put32(p + 28, offset_y);
  Put16(p + 32, 0);
  Put16(p + 34, 0);
}

void WriteGvspPayloadHeader(std::uint8_t* out, std::uint16_t block_id, std::uint32_t packet_id) {
  PutHeader(out, block_id, kGvspFormatPayload, packet_id);
}

void WriteGvspImageTrailer(std::uint8_t* out, std::uint16_t block_id, std::uint32_t packet_id, std::uint32_t height) {
  PutHeader(out, block_id, kGvspFormatTrailer, packet_id);
  std::uint8_t* p = out + kGvspHeaderSize;
  Put16(p, 0);
  Put16(p + 2, kGvspPayloadTypeImage);
  Put32(p + 4, height);
}

}  // namespace arcloop::twin_camera
