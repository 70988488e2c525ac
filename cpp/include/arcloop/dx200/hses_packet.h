#pragma once
// The DX200 High Speed Ethernet Server (HSES) robot-control packets the daemon uses: the 32-byte
// "YERC" header, and the requests and answers of status read (0x72), executing-job read (0x73) and
// position read (0x75). UDP, robot control on port 10040; every multi-byte field little-endian.
//
// Header (both directions), byte offsets:
//   0-3 "YERC" | 4-5 header size (32) | 6-7 data size | 8 reserve 0x03 | 9 division (1 = robot control)
//   10 ACK (0 request, 1 answer) | 11 request id (echoed) | 12-15 block number | 16-23 "99999999"
//   request  24-25 command | 26-27 instance | 28 attribute | 29 service | 30-31 padding
//   answer   24 service + 0x80 | 25 status | 26 added-status size (words) | 27 padding
//            28-29 added status | 30-31 padding                     (HsesAnswerLayout::kManual)
// The answer layout is the manual's (FS100/DX200 HSES manual, as in masayuki-kono/moto-hses
// docs/specs/hses-protocol.md and hsinkoyu/fs100). yrcom (PyPI) writes and reads another one,
// 24-25 command echo | 26 status | 28 added-status size | 30-31 added status (kCommandEcho); both read
// the same for a normal answer's data. The decoder knows the request it matches an answer to and tells
// the two apart by bytes 24-25 (service + 0x80 vs the echoed command), so an error reply of either
// layout gives its real status and added status.
//
// Payloads (data part after the header):
//   0x72 status:   2 x u32: data 1 (step 0x01, 1 cycle 0x02, auto 0x04, running 0x08, speed limit 0x10,
//                  teach 0x20, play 0x40, command remote 0x80), data 2 (hold by pendant 0x02, external
//                  hold 0x04, command hold 0x08, alarm 0x10, error 0x20, servo on 0x40)
//   0x73 job:      char[32] job name, u32 line (NOP = 0), u32 step, u32 speed override (0.01 %)
//   0x75 position: 13 x i32: data type (0 = pulse), figure, tool number, user frame, extended figure,
//                  axis 1..8 (pulses for a pulse instance; unused axes 0)
// Position-read instances: robot Rn = n (1..8), base Bn = 10 + n, station Sn = 20 + n; + 100 = the
// cartesian record of a robot (not used here).
//
// Real-time: every function here is noexcept and allocates nothing; malformed input gives a named
// HsesDecodeStatus, never an exception, and leaves the output untouched.
#include <array>
#include <cstddef>
#include <cstdint>

namespace arcloop {

struct HsesLayout {
  static constexpr std::size_t kHeaderBytes = 32;
  static constexpr std::size_t kMaxDataBytes = 479;  ///< 0x1DF, the largest data part
  static constexpr std::size_t kMaxPacketBytes = kHeaderBytes + kMaxDataBytes;
  static constexpr int kRobotControlPort = 10040;
  static constexpr int kFileControlPort = 10041;
  static constexpr std::uint8_t kReserve1 = 0x03;
  static constexpr std::uint8_t kDivisionRobot = 0x01;
  static constexpr std::uint8_t kDivisionFile = 0x02;
  static constexpr std::uint8_t kAckRequest = 0x00;
  static constexpr std::uint8_t kAckAnswer = 0x01;
  static constexpr std::size_t kStatusDataBytes = 8;     ///< 0x72 answer
  static constexpr std::size_t kJobDataBytes = 44;       ///< 0x73 answer
  static constexpr std::size_t kPositionDataBytes = 52;  ///< 0x75 answer (13 words)
  static constexpr std::size_t kPositionAxesOffset = 20; ///< first axis word of a 0x75 answer
};

/// Robot-control commands used by the daemon.
enum HsesCommand : std::uint16_t {
  kHsesReadStatus = 0x72,
  kHsesReadJob = 0x73,
  kHsesReadPosition = 0x75,
};

/// Service codes.
enum HsesService : std::uint8_t {
  kHsesGetAll = 0x01,
  kHsesSetAll = 0x02,
  kHsesGetSingle = 0x0E,
  kHsesSetSingle = 0x10,
};

/// Position-read (0x75) instance of a control group's pulse record: robot n (1..8) = n, base n = 10 + n,
/// station n = 20 + n.
constexpr std::uint16_t HsesRobotPulseInstance(int robot) { return static_cast<std::uint16_t>(robot); }
constexpr std::uint16_t HsesBasePulseInstance(int base) { return static_cast<std::uint16_t>(10 + base); }
constexpr std::uint16_t HsesStationPulseInstance(int station) { return static_cast<std::uint16_t>(20 + station); }

/// One request without a data part (every read the daemon sends).
struct HsesRequest {
  std::uint8_t request_id = 0;  ///< echoed by the answer; the client increments it per request
  std::uint16_t command = 0;    ///< HsesCommand
  std::uint16_t instance = 0;   ///< e.g. the control group of a position read
  std::uint8_t attribute = 0;   ///< 0 = all
  std::uint8_t service = kHsesGetAll;
};

/// The request to read one control group's position in pulses (0x75, attribute 0 = all, get all).
constexpr HsesRequest HsesPositionRequest(std::uint8_t request_id, std::uint16_t instance) {
  return HsesRequest{request_id, kHsesReadPosition, instance, 0, kHsesGetAll};
}
/// The status read request (0x72, instance 1, attribute 0, get all).
constexpr HsesRequest HsesStatusRequest(std::uint8_t request_id) {
  return HsesRequest{request_id, kHsesReadStatus, 1, 0, kHsesGetAll};
}
/// The executing-job read request of the master task (0x73, instance 1, attribute 0, get all).
constexpr HsesRequest HsesJobRequest(std::uint8_t request_id) {
  return HsesRequest{request_id, kHsesReadJob, 1, 0, kHsesGetAll};
}

/// The 32-byte request packet (data size 0, block number 0).
std::array<std::uint8_t, HsesLayout::kHeaderBytes> EncodeHsesRequest(const HsesRequest& request) noexcept;

/// Which answer sub-header layout a decoded answer used (see the file comment).
enum class HsesAnswerLayout : std::uint8_t {
  kManual = 0,       ///< 24 service + 0x80, 25 status, 26 added-status size, 28-29 added status
  kCommandEcho = 1,  ///< yrcom's: 24-25 command, 26 status, 28 added-status size, 30-31 added status
};

/// A decoded answer header; `data` points into the decoded buffer (valid while it lives).
struct HsesAnswer {
  std::uint8_t request_id = 0;
  std::uint32_t block_number = 0;
  std::uint8_t status = 0;             ///< 0x00 normal; 0x1f: see added_status; others: HsesStatusText
  std::uint8_t added_status_size = 0;  ///< words of added status (0, 1 or 2)
  std::uint16_t added_status = 0;      ///< error code (HsesAddedStatusText)
  HsesAnswerLayout layout = HsesAnswerLayout::kManual;
  const std::uint8_t* data = nullptr;  ///< the data part
  std::size_t data_size = 0;           ///< bytes of data (header field, checked against the datagram)
};

enum class HsesDecodeStatus : std::uint8_t {
  kOk = 0,
  kTooShort,          ///< fewer than 32 bytes
  kBadMagic,          ///< not "YERC"
  kBadHeaderSize,     ///< header size field is not 32
  kBadDataSize,       ///< data size field is not the datagram's data part (32 + data size bytes), or above 479
  kNotAnAnswer,       ///< ACK byte is not 1
  kWrongDivision,     ///< not robot control
  kWrongRequestId,    ///< answers another request (a late answer to an earlier one)
  kWrongCommand,      ///< bytes 24-25 fit neither layout for the request's command and service
  kControllerError,   ///< the controller refused the request: status != 0 (status/added status set)
  kBadPayload,        ///< status 0 but the data part is too short or of the wrong type for the command
};

/// "ok", "too_short", "bad_magic", ... (static strings).
const char* HsesDecodeStatusName(HsesDecodeStatus status) noexcept;
/// The manual's text of an answer status byte ("requested command is not defined", ...); "unknown
/// status" for a code the manual does not list.
const char* HsesStatusText(std::uint8_t status) noexcept;
/// The manual's text of an added status code (0xA001 "instance error", ...); "unknown added status".
const char* HsesAddedStatusText(std::uint16_t added_status) noexcept;

/// Decodes the answer to `request` in `data[0, size)`. kOk: `answer` holds the header and the data
/// part. kControllerError: `answer` holds the header (status, added status), its data is not to be
/// used. Any other status leaves `answer` untouched.
HsesDecodeStatus DecodeHsesAnswer(const std::uint8_t* data, std::size_t size, const HsesRequest& request,
                                  HsesAnswer* answer) noexcept;

/// Encodes an answer in the manual's layout (the emulator's and the tests' direction): data size =
/// `data_size` (<= 479), block number 0x80000000 (a single, last block), added-status size 1 when
/// `added_status` != 0. Returns the bytes written to `out` (32 + data_size), 0 if `capacity` is short.
std::size_t EncodeHsesAnswer(const HsesRequest& request, std::uint8_t status, std::uint16_t added_status,
                             const std::uint8_t* data, std::size_t data_size, std::uint8_t* out,
                             std::size_t capacity) noexcept;

/// A 0x75 record.
struct HsesPosition {
  std::int32_t data_type = 0;        ///< 0 pulse; 16 base, 17 robot, 18 tool, 19.. user frames (cartesian)
  std::int32_t figure = 0;           ///< configuration bits (cartesian records)
  std::int32_t tool = 0;             ///< tool number
  std::int32_t user_frame = 0;       ///< user frame number
  std::int32_t extended_figure = 0;
  std::array<std::int32_t, 8> axes{};  ///< pulses (pulse record), unused axes 0
};

/// Decodes the data of a kOk position answer. kBadPayload when the data part is shorter than the
/// five leading words plus `min_axes` axes (6 for a robot, 2 for the D500B), or is not a pulse record
/// (data type != 0). Axes past the data part read 0.
HsesDecodeStatus DecodeHsesPosition(const HsesAnswer& answer, int min_axes, HsesPosition* position) noexcept;

/// The two status words of a 0x72 answer.
struct HsesStatusWords {
  std::uint32_t data1 = 0;
  std::uint32_t data2 = 0;
};

/// Status data 1 / data 2 bits (see the file comment).
enum HsesStatusBit : std::uint32_t {
  kHsesStep = 0x01, kHsesOneCycle = 0x02, kHsesAuto = 0x04, kHsesRunning = 0x08, kHsesSpeedLimit = 0x10,
  kHsesTeach = 0x20, kHsesPlay = 0x40, kHsesCommandRemote = 0x80,  // data 1
  kHsesHoldPendant = 0x02, kHsesHoldExternal = 0x04, kHsesHoldCommand = 0x08, kHsesAlarm = 0x10,
  kHsesError = 0x20, kHsesServoOn = 0x40,  // data 2
};

/// Decodes the data of a kOk status answer (kBadPayload when shorter than 8 bytes).
HsesDecodeStatus DecodeHsesStatus(const HsesAnswer& answer, HsesStatusWords* status) noexcept;

/// The Dx200Flag bits (arcloop/dx200/dx200_state.h, the MotoPlus stream's word 16) of the status words:
/// any of the three holds -> kDx200Hold, speed limit -> kDx200SafetySpeed, the rest one to one.
std::uint32_t HsesStatusToDx200Flags(const HsesStatusWords& status) noexcept;

/// A 0x73 record.
struct HsesJobInfo {
  std::array<char, 33> name{};  ///< NUL-terminated job name (up to 32 characters)
  std::int32_t line = 0;        ///< executing line (NOP = 0)
  std::int32_t step = 0;        ///< step (motion) number
  std::int32_t speed_override = 0;  ///< 0.01 %
};

/// Decodes the data of a kOk job answer (kBadPayload when shorter than 44 bytes).
HsesDecodeStatus DecodeHsesJobInfo(const HsesAnswer& answer, HsesJobInfo* job) noexcept;

}  // namespace arcloop
