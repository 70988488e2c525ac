#pragma once
// GVSP packets (GigE Vision Stream Protocol, GigE Vision 1.2 section 20, standard ID mode) of one
// image block, as the twin's GigE Vision camera (arcloop-gv-camera) sends them: a data leader
// (packet id 0), data payload packets (1..n), a data trailer (n + 1). All fields big-endian.
//
// Header (8 bytes): 0 u16 status (0: success); 2 u16 block_id (the frame counter, 1..65535, 0 is
// invalid); 4 u8 packet format (bit 7 EI = 0: standard ID; low nibble 1 leader, 2 trailer, 3 payload);
// 5 u24 packet_id.
// Image leader (36 bytes after the header): 0 u16 reserved; 2 u16 payload type (0x0001 image);
// 4 u32 timestamp high; 8 u32 timestamp low (ticks of the camera, GevTimestampTickFrequency per s);
// 12 u32 pixel format (PFNC); 16 u32 size x; 20 u32 size y; 24 u32 offset x; 28 u32 offset y;
// 32 u16 padding x; 34 u16 padding y.  Image trailer (8 bytes after the header): 0 u16 reserved;
// 2 u16 payload type; 4 u32 size y.
// A payload packet carries (packet size - kGvspPacketOverhead) bytes of the image, row-major.
//
// Also the GigE Vision bootstrap registers the twin camera reads (GigE Vision 1.2 table 28-1, the
// names Aravis uses in arvgvcpprivate.h) and the register map of Aravis's fake camera
// (arvfakecamera.h), so the camera's code names every address once.
//
// Real time: the writers only store bytes into the caller's buffer (no allocation, no throw).
#include <cstddef>
#include <cstdint>

namespace arcloop::twin_camera {

inline constexpr std::size_t kGvspHeaderSize = 8;
inline constexpr std::size_t kGvspLeaderSize = kGvspHeaderSize + 36;
inline constexpr std::size_t kGvspTrailerSize = kGvspHeaderSize + 8;
/// IPv4 (20) + UDP (8) + GVSP header (8): GevSCPSPacketSize counts the IP and UDP headers too.
inline constexpr std::size_t kGvspPacketOverhead = 20 + 8 + kGvspHeaderSize;
inline constexpr std::uint8_t kGvspFormatLeader = 0x01;
inline constexpr std::uint8_t kGvspFormatTrailer = 0x02;
inline constexpr std::uint8_t kGvspFormatPayload = 0x03;
inline constexpr std::uint16_t kGvspPayloadTypeImage = 0x0001;

/// PFNC pixel formats (the GenICam codes; Mono16 pixels are little-endian in the payload).
inline constexpr std::uint32_t kPixelFormatMono8 = 0x01080001;
inline constexpr std::uint32_t kPixelFormatMono16 = 0x01100007;

// GigE Vision bootstrap registers (byte addresses).
inline constexpr std::uint32_t kGvbsCurrentIpAddress = 0x0024;
inline constexpr std::uint32_t kGvbsModelName = 0x0068;          ///< 32-byte string
inline constexpr std::uint32_t kGvbsSerialNumber = 0x00d8;       ///< 16-byte string
inline constexpr std::uint32_t kGvbsTimestampTickFrequencyHigh = 0x093c;
inline constexpr std::uint32_t kGvbsTimestampTickFrequencyLow = 0x0940;
inline constexpr std::uint32_t kGvbsControlChannelPrivilege = 0x0a00;  ///< CCP: 0 = no controller
inline constexpr std::uint32_t kGvbsStreamChannel0Port = 0x0d00;        ///< SCP0: bits 0-15 host port
inline constexpr std::uint32_t kGvbsStreamChannel0PacketSize = 0x0d04;  ///< SCPS0: bits 0-15 bytes
inline constexpr std::uint32_t kGvbsStreamChannel0Address = 0x0d18;     ///< SCDA0: destination IPv4
inline constexpr std::uint32_t kGvbsStreamChannel0SourcePort = 0x0d1c;  ///< SCSP0 (GigE Vision 1.1+)

// Aravis's fake camera (arvfakecamera.h, arv-fake-camera.xml).
inline constexpr std::uint32_t kFakeWidth = 0x100;
inline constexpr std::uint32_t kFakeHeight = 0x104;
inline constexpr std::uint32_t kFakeBinningHorizontal = 0x108;
inline constexpr std::uint32_t kFakeBinningVertical = 0x10c;
inline constexpr std::uint32_t kFakeSensorHeight = 0x118;
inline constexpr std::uint32_t kFakeSensorWidth = 0x11c;
inline constexpr std::uint32_t kFakeAcquisition = 0x124;   ///< 1 while acquiring (AcquisitionStart)
inline constexpr std::uint32_t kFakePixelFormat = 0x128;
inline constexpr std::uint32_t kFakeOffsetX = 0x130;
inline constexpr std::uint32_t kFakeOffsetY = 0x134;
inline constexpr std::uint32_t kFakeFramePeriodUs = 0x138;
inline constexpr std::uint32_t kFakeTriggerMode = 0x300;
inline constexpr std::uint32_t kFakeTriggerSource = 0x304;
inline constexpr std::uint32_t kFakeTriggerActivation = 0x308;
inline constexpr std::uint32_t kFakeTriggerSoftware = 0x30c;

/// Bytes of image data one payload packet of GevSCPSPacketSize `packet_size` carries (0 if too small).
constexpr std::size_t GvspDataPerPacket(std::uint32_t packet_size) {
  return packet_size > kGvspPacketOverhead ? packet_size - kGvspPacketOverhead : 0;
}

/// Writes the image leader of block `block_id` (packet id 0) into `out` (kGvspLeaderSize bytes).
/// `timestamp_ticks`: the frame's time in camera ticks; sizes and offsets in pixels.
void WriteGvspImageLeader(std::uint8_t* out, std::uint16_t block_id, std::uint64_t timestamp_ticks,
                          std::uint32_t pixel_format, std::uint32_t width, std::uint32_t height,
                          std::uint32_t offset_x, std::uint32_t offset_y);

/// Writes the 8-byte header of payload packet `packet_id` (1..) of block `block_id` into `out`.
void WriteGvspPayloadHeader(std::uint8_t* out, std::uint16_t block_id, std::uint32_t packet_id);

/// Writes the image trailer of block `block_id` (packet id `packet_id`, the last) into `out`
/// (kGvspTrailerSize bytes); `height` in rows.
void WriteGvspImageTrailer(std::uint8_t* out, std::uint16_t block_id, std::uint32_t packet_id, std::uint32_t height);

}  // namespace arcloop::twin_camera
