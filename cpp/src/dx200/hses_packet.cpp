#include "arcloop/dx200/hses_packet.h"

#include <cstring>

#include "arcloop/dx200/dx200_state.h"

namespace arcloop {

namespace {
constexpr std::uint8_t kMagic[4] = {'Y', 'E', 'R', 'C'};
constexpr std::uint8_t kReserve2[8] = {'9', '9', '9', '9', '9', '9', '9', '9'};
constexpr std::uint32_t kLastBlock = 0x80000000u;

// Little-endian on every host (byte by byte, no aliasing).
std::uint16_t U16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | (static_cast<std::uint16_t>(p[1]) << 8));
}
std::uint32_t U32(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
         (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
}
std::int32_t I32(const std::uint8_t* p) {
  const std::uint32_t u = U32(p);
  std::int32_t v;
  std::memcpy(&v, &u, sizeof v);
  return v;
}
void PutU16(std::uint8_t* p, std::uint16_t v) {
  p[0] = static_cast<std::uint8_t>(v & 0xff);
  p[1] = static_cast<std::uint8_t>(v >> 8);
}
void PutU32(std::uint8_t* p, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>((v >> (8 * i)) & 0xff);
}

// Bytes 0-23 of either direction.
void PutCommonHeader(std::uint8_t* out, std::uint16_t data_size, std::uint8_t ack, std::uint8_t request_id,
                     std::uint32_t block) {
  std::memcpy(out, kMagic, 4);
  PutU16(out + 4, static_cast<std::uint16_t>(HsesLayout::kHeaderBytes));
  PutU16(out + 6, data_size);
  out[8] = HsesLayout::kReserve1;
  out[9] = HsesLayout::kDivisionRobot;
  out[10] = ack;
  out[11] = request_id;
  PutU32(out + 12, block);
  std::memcpy(out + 16, kReserve2, 8);
}
}  // namespace

std::array<std::uint8_t, HsesLayout::kHeaderBytes> EncodeHsesRequest(const HsesRequest& r) noexcept {
  std::array<std::uint8_t, HsesLayout::kHeaderBytes> out{};
  PutCommonHeader(out.data(), 0, HsesLayout::kAckRequest, r.request_id, 0);
  PutU16(out.data() + 24, r.command);
  PutU16(out.data() + 26, r.instance);
  out[28] = r.attribute;
  out[29] = r.service;
  PutU16(out.data() + 30, 0);
  return out;
}

std::size_t EncodeHsesAnswer(const HsesRequest& r, std::uint8_t status, std::uint16_t added_status,
                             const std::uint8_t* data, std::size_t data_size, std::uint8_t* out,
                             std::size_t capacity) noexcept {
  if (out == nullptr || data_size > HsesLayout::kMaxDataBytes || (data == nullptr && data_size > 0)) return 0;
  const std::size_t n = HsesLayout::kHeaderBytes + data_size;
  if (capacity < n) return 0;
  PutCommonHeader(out, static_cast<std::uint16_t>(data_size), HsesLayout::kAckAnswer, r.request_id, kLastBlock);
  out[24] = static_cast<std::uint8_t>(r.service | 0x80);
  out[25] = status;
  out[26] = added_status != 0 ? 1 : 0;
  out[27] = 0;
  PutU16(out + 28, added_status);
  PutU16(out + 30, 0);
  if (data_size > 0) std::memcpy(out + HsesLayout::kHeaderBytes, data, data_size);
  return n;
}

HsesDecodeStatus DecodeHsesAnswer(const std::uint8_t* data, std::size_t size, const HsesRequest& request,
                                  HsesAnswer* answer) noexcept {
  using L = HsesLayout;
  if (data == nullptr || answer == nullptr || size < L::kHeaderBytes) return HsesDecodeStatus::kTooShort;
  if (std::memcmp(data, kMagic, 4) != 0) return HsesDecodeStatus::kBadMagic;
  if (U16(data + 4) != L::kHeaderBytes) return HsesDecodeStatus::kBadHeaderSize;
  const std::size_t data_size = U16(data + 6);
  if (data_size > L::kMaxDataBytes || size != L::kHeaderBytes + data_size) return HsesDecodeStatus::kBadDataSize;
  if (data[10] != L::kAckAnswer) return HsesDecodeStatus::kNotAnAnswer;
  if (data[9] != L::kDivisionRobot) return HsesDecodeStatus::kWrongDivision;
  if (data[11] != request.request_id) return HsesDecodeStatus::kWrongRequestId;
  HsesAnswer a;
  // The manual's layout first: byte 24 is the request's service + 0x80 (a command echo in yrcom's
  // layout is the command's low byte, 0x72..0x75 for the reads here, and 0 in byte 25).
  if (data[24] == static_cast<std::uint8_t>(request.service | 0x80)) {
    a.layout = HsesAnswerLayout::kManual;
    a.status = data[25];
    a.added_status_size = data[26];
    a.added_status = U16(data + 28);
  } else if (U16(data + 24) == request.command) {
    a.layout = HsesAnswerLayout::kCommandEcho;
    a.status = data[26];
    a.added_status_size = data[28];
    a.added_status = U16(data + 30);
  } else {
    return HsesDecodeStatus::kWrongCommand;
  }
  a.request_id = data[11];
  a.block_number = U32(data + 12);
  a.data = data + L::kHeaderBytes;
  a.data_size = data_size;
  *answer = a;
  return a.status == 0 ? HsesDecodeStatus::kOk : HsesDecodeStatus::kControllerError;
}

HsesDecodeStatus DecodeHsesPosition(const HsesAnswer& a, int min_axes, HsesPosition* position) noexcept {
  if (position == nullptr || a.data == nullptr || min_axes < 0 || min_axes > 8) return HsesDecodeStatus::kBadPayload;
  if (a.data_size < HsesLayout::kPositionAxesOffset + 4 * static_cast<std::size_t>(min_axes) || a.data_size % 4 != 0)
    return HsesDecodeStatus::kBadPayload;
  const std::int32_t type = I32(a.data);
  if (type != 0) return HsesDecodeStatus::kBadPayload;  // a cartesian record where pulses were asked for
  HsesPosition p;
  p.data_type = type;
  p.figure = I32(a.data + 4);
  p.tool = I32(a.data + 8);
  p.user_frame = I32(a.data + 12);
  p.extended_figure = I32(a.data + 16);
  const std::size_t n_axes = (a.data_size - HsesLayout::kPositionAxesOffset) / 4;
  for (std::size_t i = 0; i < p.axes.size(); ++i)
    p.axes[i] = i < n_axes ? I32(a.data + HsesLayout::kPositionAxesOffset + 4 * i) : 0;
  *position = p;
  return HsesDecodeStatus::kOk;
}

HsesDecodeStatus DecodeHsesStatus(const HsesAnswer& a, HsesStatusWords* status) noexcept {
  if (status == nullptr || a.data == nullptr || a.data_size < HsesLayout::kStatusDataBytes)
    return HsesDecodeStatus::kBadPayload;
  status->data1 = U32(a.data);
  status->data2 = U32(a.data + 4);
  return HsesDecodeStatus::kOk;
}

std::uint32_t HsesStatusToDx200Flags(const HsesStatusWords& s) noexcept {
  std::uint32_t f = 0;
  const std::uint32_t d1 = s.data1;
  const std::uint32_t d2 = s.data2;
  if (d1 & kHsesStep) f |= kDx200Step;
  if (d1 & kHsesOneCycle) f |= kDx200OneCycle;
  if (d1 & kHsesAuto) f |= kDx200Auto;
  if (d1 & kHsesRunning) f |= kDx200Running;
  if (d1 & kHsesSpeedLimit) f |= kDx200SafetySpeed;
  if (d1 & kHsesTeach) f |= kDx200Teach;
  if (d1 & kHsesPlay) f |= kDx200Play;
  if (d1 & kHsesCommandRemote) f |= kDx200CommandRemote;
  if (d2 & (kHsesHoldPendant | kHsesHoldExternal | kHsesHoldCommand)) f |= kDx200Hold;
  if (d2 & kHsesAlarm) f |= kDx200Alarm;
  if (d2 & kHsesError) f |= kDx200Error;
  if (d2 & kHsesServoOn) f |= kDx200ServoOn;
  return f;
}

HsesDecodeStatus DecodeHsesJobInfo(const HsesAnswer& a, HsesJobInfo* job) noexcept {
  if (job == nullptr || a.data == nullptr || a.data_size < HsesLayout::kJobDataBytes)
    return HsesDecodeStatus::kBadPayload;
  HsesJobInfo j;
  for (std::size_t i = 0; i < 32; ++i) {
    const char c = static_cast<char>(a.data[i]);
    if (c == '\0') break;
    j.name[i] = c;
  }
  j.line = I32(a.data + 32);
  j.step = I32(a.data + 36);
  j.speed_override = I32(a.data + 40);
  *job = j;
  return HsesDecodeStatus::kOk;
}

const char* HsesDecodeStatusName(HsesDecodeStatus s) noexcept {
  switch (s) {
    case HsesDecodeStatus::kOk: return "ok";
    case HsesDecodeStatus::kTooShort: return "too_short";
    case HsesDecodeStatus::kBadMagic: return "bad_magic";
    case HsesDecodeStatus::kBadHeaderSize: return "bad_header_size";
    case HsesDecodeStatus::kBadDataSize: return "bad_data_size";
    case HsesDecodeStatus::kNotAnAnswer: return "not_an_answer";
    case HsesDecodeStatus::kWrongDivision: return "wrong_division";
    case HsesDecodeStatus::kWrongRequestId: return "wrong_request_id";
    case HsesDecodeStatus::kWrongCommand: return "wrong_command";
    case HsesDecodeStatus::kControllerError: return "controller_error";
    case HsesDecodeStatus::kBadPayload: return "bad_payload";
  }
  return "unknown";
}

const char* HsesStatusText(std::uint8_t status) noexcept {
  switch (status) {
    case 0x00: return "normal";
    case 0x01: return "request not executable in the current state";
    case 0x08: return "requested command is not defined";
    case 0x09: return "invalid element number of the data";
    case 0x1f: return "abnormal answer (see the added status)";
    case 0x28: return "the requested instance does not exist for this command";
  }
  return "unknown status";
}

const char* HsesAddedStatusText(std::uint16_t added) noexcept {
  switch (added) {
    case 0x0000: return "none";
    case 0x1010: return "command error";
    case 0x1011: return "error in number of command operands";
    case 0x1012: return "command operand value range over";
    case 0x1013: return "command operand length error";
    case 0x2010: return "manipulator operating";
    case 0x2060: return "error/alarm occurring";
    case 0x2070: return "servo off";
    case 0x2080: return "incorrect mode";
    case 0x2100: return "command remote not set";
    case 0x2110: return "this data cannot be accessed";
    case 0x3370: return "incorrect control group";
    case 0xA000: return "undefined command";
    case 0xA001: return "instance error";
    case 0xA002: return "attribute error";
    case 0xA100: return "answer data part size error (hardware limit)";
    case 0xA101: return "answer data part size error (software limit)";
    case 0xB002: return "data use prohibited";
    case 0xB003: return "requested data size error";
    case 0xB004: return "data out of range";
    case 0xB005: return "data undefined";
    case 0xB008: return "control group setting error";
    case 0xC001: return "system error (data area setting)";
    case 0xC002: return "system error (over the answer data area)";
    case 0xC003: return "system error (data element size)";
    case 0xCFFF: return "other error";
    case 0xD8F1: return "busy: processing another command";
    case 0xD8FA: return "busy: transmission exclusive error";
    case 0xE444: return "busy: processing another command";
    case 0xE49D: return "format error (data size 0)";
    case 0xE49E: return "format error (frame size over)";
    case 0xE49F: return "format error (frame size 0)";
    case 0xE4A1: return "format error (block number)";
    case 0xE4A2: return "format error (ACK)";
    case 0xE4A3: return "format error (processing division)";
    case 0xE4A4: return "format error (access level)";
    case 0xE4A5: return "format error (header size)";
    case 0xE4A6: return "format error (identifier)";
    case 0xE4A7: return "format error (command size and frame size differ)";
    case 0xFFF6: return "busy: too many requests";
  }
  return "unknown added status";
}

}  // namespace arcloop
