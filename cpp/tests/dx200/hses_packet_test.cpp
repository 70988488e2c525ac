#include "arcloop/dx200/hses_packet.h"

#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "arcloop/dx200/dx200_state.h"

namespace arcloop {
namespace {

// ---- fixtures ---------------------------------------------------------------------------------
// Made with yrcom 0.3.1 (PyPI, the independent implementation), .venv/bin/python:
//   from yrcom.hses_client import HsesClient, _decode_position, _decode_status, _decode_job
//   from yrcom.hses_server_codec import encode_response, encode_error, decode_request
//   requests: HsesClient._build(cmd, instance, attribute, service, req_id), checked by decode_request;
//   answers:  encode_response(cmd, req_id, data) with data = struct.pack("<13i", ...) (0x75),
//             struct.pack("<2I", d1, d2) (0x72), name.ljust(32, b"\0") + struct.pack("<3I", ...) (0x73);
//   error:    encode_error(0x75, 8, 0x1F, 0xA001).
// The comment above each answer is what yrcom's own decoder (_decode_position/_status/_job) reads
// from its data part. yrcom writes answers in its command-echo layout (bytes 24-25 = the command).
// kRb1PositionRequestId7: yrcom HsesClient._build(117, 1, 0, 1, 7); decode_request -> cmd=0x75 inst=1 attr=0 svc=1 id=7
const std::vector<std::uint8_t> kRb1PositionRequestId7 = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x00, 0x00, 0x03, 0x01, 0x00, 0x07, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x75, 0x00, 0x01, 0x00, 0x00, 0x01, 0x00, 0x00,
};
// kRb2PositionRequestId8: yrcom HsesClient._build(117, 2, 0, 1, 8); decode_request -> cmd=0x75 inst=2 attr=0 svc=1 id=8
const std::vector<std::uint8_t> kRb2PositionRequestId8 = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x00, 0x00, 0x03, 0x01, 0x00, 0x08, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x75, 0x00, 0x02, 0x00, 0x00, 0x01, 0x00, 0x00,
};
// kSt1PositionRequestId9: yrcom HsesClient._build(117, 21, 0, 1, 9); decode_request -> cmd=0x75 inst=21 attr=0 svc=1 id=9
const std::vector<std::uint8_t> kSt1PositionRequestId9 = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x00, 0x00, 0x03, 0x01, 0x00, 0x09, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x75, 0x00, 0x15, 0x00, 0x00, 0x01, 0x00, 0x00,
};
// kStatusRequestId10: yrcom HsesClient._build(114, 1, 0, 1, 10); decode_request -> cmd=0x72 inst=1 attr=0 svc=1 id=10
const std::vector<std::uint8_t> kStatusRequestId10 = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x00, 0x00, 0x03, 0x01, 0x00, 0x0a, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x72, 0x00, 0x01, 0x00, 0x00, 0x01, 0x00, 0x00,
};
// kJobRequestId11: yrcom HsesClient._build(115, 1, 0, 1, 11); decode_request -> cmd=0x73 inst=1 attr=0 svc=1 id=11
const std::vector<std::uint8_t> kJobRequestId11 = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x00, 0x00, 0x03, 0x01, 0x00, 0x0b, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x73, 0x00, 0x01, 0x00, 0x00, 0x01, 0x00, 0x00,
};
// position answer: {'pos_S': 123456, 'pos_L': -98765, 'pos_U': 4321, 'pos_R': -1, 'pos_B': 2147483647, 'pos_T': -2147483648}
const std::vector<std::uint8_t> kRb1PositionAnswerYrcom = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x34, 0x00, 0x03, 0x01, 0x01, 0x07, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x75, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x03, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x40, 0xe2, 0x01, 0x00, 0x33, 0x7e, 0xfe, 0xff, 0xe1, 0x10, 0x00, 0x00,
    0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f, 0x00, 0x00, 0x00, 0x80, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00,
};
// station answer: {'pos_S': 250000, 'pos_L': -125000, 'pos_U': 0, 'pos_R': 0, 'pos_B': 0, 'pos_T': 0}
const std::vector<std::uint8_t> kSt1PositionAnswerYrcom = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x34, 0x00, 0x03, 0x01, 0x01, 0x09, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x75, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x90, 0xd0, 0x03, 0x00, 0xb8, 0x17, 0xfe, 0xff, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00,
};
// status answer: {'step': False, 'one_cycle': False, 'auto': True, 'running': True, 'speed_limit': False, 'teach': False, 'play': True, 'cmd_remote': True, 'hold_pendant': False, 'hold_external': False, 'hold_cmd': True, 'alarm': False, 'error': False, 'servo_on': True}
const std::vector<std::uint8_t> kStatusAnswerYrcom = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x08, 0x00, 0x03, 0x01, 0x01, 0x0a, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x72, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0xcc, 0x00, 0x00, 0x00, 0x48, 0x00, 0x00, 0x00,
};
// job answer: {'job_name': 'LAYER_017', 'job_line': 42, 'job_step': 17, 'job_speed': 10000}
const std::vector<std::uint8_t> kJobAnswerYrcom = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x2c, 0x00, 0x03, 0x01, 0x01, 0x0b, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x73, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x4c, 0x41, 0x59, 0x45, 0x52, 0x5f, 0x30, 0x31, 0x37, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x2a, 0x00, 0x00, 0x00, 0x11, 0x00, 0x00, 0x00, 0x10, 0x27, 0x00, 0x00,
};
// error answer: yrcom encode_error(0x75, 8, 0x1F, 0xA001)
const std::vector<std::uint8_t> kRb2ErrorAnswerYrcom = {
    0x59, 0x45, 0x52, 0x43, 0x20, 0x00, 0x00, 0x00, 0x03, 0x01, 0x01, 0x08, 0x00, 0x00, 0x00, 0x00,
    0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x39, 0x75, 0x00, 0x1f, 0x00, 0x01, 0x00, 0x01, 0xa0,
};

// The same RB1 answer in the manual's layout, written by hand from the spec
// (masayuki-kono/moto-hses docs/specs/hses-protocol.md; the FS100/DX200 HSES manual):
// block number 0x80000000 (single answer), 24 service 0x01 + 0x80, 25 status 0, 26 added size 0.
const std::vector<std::uint8_t> kRb1PositionAnswerManual = {
    'Y', 'E', 'R', 'C', 0x20, 0x00, 0x34, 0x00,  // magic, header size 32, data size 52
    0x03, 0x01, 0x01, 0x07,                      // reserve, division robot, ACK answer, request id 7
    0x00, 0x00, 0x00, 0x80,                      // block number 0x80000000
    '9', '9', '9', '9', '9', '9', '9', '9',      // reserve 2
    0x81, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,  // service + 0x80, status, added size, pad, added, pad
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,  // data type 0 (pulse), figure
    0x03, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,  // tool 3, user frame 0
    0x00, 0x00, 0x00, 0x00,                          // extended figure
    0x40, 0xe2, 0x01, 0x00, 0x33, 0x7e, 0xfe, 0xff,  // S 123456, L -98765
    0xe1, 0x10, 0x00, 0x00, 0xff, 0xff, 0xff, 0xff,  // U 4321, R -1
    0xff, 0xff, 0xff, 0x7f, 0x00, 0x00, 0x00, 0x80,  // B 2^31-1, T -2^31
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,  // axes 7, 8
};
// An error answer to the RB2 request in the manual's layout: status 0x1f, 1 word of added status
// 0xA001 (instance error).
const std::vector<std::uint8_t> kRb2ErrorAnswerManual = {
    'Y', 'E', 'R', 'C', 0x20, 0x00, 0x00, 0x00, 0x03, 0x01, 0x01, 0x08, 0x00, 0x00, 0x00, 0x80,
    '9', '9', '9', '9', '9', '9', '9', '9',
    0x81, 0x1f, 0x01, 0x00, 0x01, 0xa0, 0x00, 0x00,
};

HsesDecodeStatus Decode(const std::vector<std::uint8_t>& bytes, const HsesRequest& req, HsesAnswer* a) {
  return DecodeHsesAnswer(bytes.data(), bytes.size(), req, a);
}

// ---- requests ---------------------------------------------------------------------------------

TEST(HsesPacket, RequestsMatchYrcomBytes) {
  const auto check = [](const HsesRequest& r, const std::vector<std::uint8_t>& expected) {
    const auto bytes = EncodeHsesRequest(r);
    EXPECT_EQ(std::vector<std::uint8_t>(bytes.begin(), bytes.end()), expected)
        << "command 0x" << std::hex << r.command << " instance " << std::dec << r.instance;
  };
  check(HsesPositionRequest(7, HsesRobotPulseInstance(1)), kRb1PositionRequestId7);
  check(HsesPositionRequest(8, HsesRobotPulseInstance(2)), kRb2PositionRequestId8);
  check(HsesPositionRequest(9, HsesStationPulseInstance(1)), kSt1PositionRequestId9);
  check(HsesStatusRequest(10), kStatusRequestId10);
  check(HsesJobRequest(11), kJobRequestId11);
}

TEST(HsesPacket, GroupInstancesFollowTheSpec) {
  EXPECT_EQ(HsesRobotPulseInstance(1), 1);
  EXPECT_EQ(HsesRobotPulseInstance(2), 2);
  EXPECT_EQ(HsesBasePulseInstance(1), 11);
  EXPECT_EQ(HsesStationPulseInstance(1), 21);
  EXPECT_EQ(HsesStationPulseInstance(3), 23);
}

// ---- answers ----------------------------------------------------------------------------------

TEST(HsesPacket, DecodesYrcomPositionAnswer) {
  HsesAnswer a;
  const HsesRequest req = HsesPositionRequest(7, 1);
  ASSERT_EQ(Decode(kRb1PositionAnswerYrcom, req, &a), HsesDecodeStatus::kOk);
  EXPECT_EQ(a.layout, HsesAnswerLayout::kCommandEcho);
  EXPECT_EQ(a.request_id, 7);
  EXPECT_EQ(a.status, 0);
  EXPECT_EQ(a.data_size, 52u);
  HsesPosition p;
  ASSERT_EQ(DecodeHsesPosition(a, 6, &p), HsesDecodeStatus::kOk);
  EXPECT_EQ(p.data_type, 0);
  EXPECT_EQ(p.tool, 3);
  // What yrcom's _decode_position read from the same bytes.
  const std::int32_t yrcom_axes[6] = {123456, -98765, 4321, -1, 2147483647, -2147483647 - 1};
  for (int i = 0; i < 6; ++i) EXPECT_EQ(p.axes[i], yrcom_axes[i]) << "axis " << i + 1;
  EXPECT_EQ(p.axes[6], 0);
  EXPECT_EQ(p.axes[7], 0);
}

TEST(HsesPacket, DecodesManualLayoutToTheSameValues) {
  HsesAnswer manual;
  HsesAnswer yrcom;
  const HsesRequest req = HsesPositionRequest(7, 1);
  ASSERT_EQ(Decode(kRb1PositionAnswerManual, req, &manual), HsesDecodeStatus::kOk);
  ASSERT_EQ(Decode(kRb1PositionAnswerYrcom, req, &yrcom), HsesDecodeStatus::kOk);
  EXPECT_EQ(manual.layout, HsesAnswerLayout::kManual);
  EXPECT_EQ(manual.block_number, 0x80000000u);
  HsesPosition pm;
  HsesPosition py;
  ASSERT_EQ(DecodeHsesPosition(manual, 6, &pm), HsesDecodeStatus::kOk);
  ASSERT_EQ(DecodeHsesPosition(yrcom, 6, &py), HsesDecodeStatus::kOk);
  EXPECT_EQ(pm.axes, py.axes);
  EXPECT_EQ(pm.tool, py.tool);
}

TEST(HsesPacket, EncodesAnswersInTheManualLayout) {
  const HsesRequest req = HsesPositionRequest(7, 1);
  const std::uint8_t* data = kRb1PositionAnswerManual.data() + HsesLayout::kHeaderBytes;
  std::uint8_t out[HsesLayout::kMaxPacketBytes];
  const std::size_t n = EncodeHsesAnswer(req, 0, 0, data, 52, out, sizeof out);
  EXPECT_EQ(std::vector<std::uint8_t>(out, out + n), kRb1PositionAnswerManual);
  const std::size_t e = EncodeHsesAnswer(HsesPositionRequest(8, 2), 0x1f, 0xA001, nullptr, 0, out, sizeof out);
  EXPECT_EQ(std::vector<std::uint8_t>(out, out + e), kRb2ErrorAnswerManual);
  EXPECT_EQ(EncodeHsesAnswer(req, 0, 0, data, 52, out, 83), 0u) << "capacity one byte short";
  EXPECT_EQ(EncodeHsesAnswer(req, 0, 0, out, 480, out, sizeof out), 0u) << "data above 479 bytes";
}

TEST(HsesPacket, DecodesStationWithTwoAxes) {
  HsesAnswer a;
  ASSERT_EQ(Decode(kSt1PositionAnswerYrcom, HsesPositionRequest(9, 21), &a), HsesDecodeStatus::kOk);
  HsesPosition p;
  ASSERT_EQ(DecodeHsesPosition(a, 2, &p), HsesDecodeStatus::kOk);
  EXPECT_EQ(p.axes[0], 250000);
  EXPECT_EQ(p.axes[1], -125000);
}

TEST(HsesPacket, DecodesStatusLikeYrcomAndMapsToStreamFlags) {
  HsesAnswer a;
  ASSERT_EQ(Decode(kStatusAnswerYrcom, HsesStatusRequest(10), &a), HsesDecodeStatus::kOk);
  HsesStatusWords s;
  ASSERT_EQ(DecodeHsesStatus(a, &s), HsesDecodeStatus::kOk);
  EXPECT_EQ(s.data1, 0xccu);
  EXPECT_EQ(s.data2, 0x48u);
  // yrcom's _decode_status: auto, running, play, cmd_remote, hold_cmd, servo_on; nothing else.
  const std::uint32_t f = HsesStatusToDx200Flags(s);
  EXPECT_EQ(f, static_cast<std::uint32_t>(kDx200Auto | kDx200Running | kDx200Play | kDx200CommandRemote |
                                          kDx200Hold | kDx200ServoOn));
}

TEST(HsesPacket, MapsEveryStatusBitToItsStreamFlag) {
  struct Case {
    std::uint32_t d1, d2, flag;
  };
  const Case cases[] = {
      {0x01, 0, kDx200Step},          {0x02, 0, kDx200OneCycle},     {0x04, 0, kDx200Auto},
      {0x08, 0, kDx200Running},       {0x10, 0, kDx200SafetySpeed},  {0x20, 0, kDx200Teach},
      {0x40, 0, kDx200Play},          {0x80, 0, kDx200CommandRemote}, {0, 0x02, kDx200Hold},
      {0, 0x04, kDx200Hold},          {0, 0x08, kDx200Hold},         {0, 0x10, kDx200Alarm},
      {0, 0x20, kDx200Error},         {0, 0x40, kDx200ServoOn},      {0, 0x01, 0},
      {0x100, 0x80, 0},
  };
  for (const Case& c : cases)
    EXPECT_EQ(HsesStatusToDx200Flags({c.d1, c.d2}), c.flag) << "data1 0x" << std::hex << c.d1 << " data2 0x" << c.d2;
}

TEST(HsesPacket, DecodesJobInfoLikeYrcom) {
  HsesAnswer a;
  ASSERT_EQ(Decode(kJobAnswerYrcom, HsesJobRequest(11), &a), HsesDecodeStatus::kOk);
  HsesJobInfo j;
  ASSERT_EQ(DecodeHsesJobInfo(a, &j), HsesDecodeStatus::kOk);
  EXPECT_STREQ(j.name.data(), "LAYER_017");
  EXPECT_EQ(j.line, 42);
  EXPECT_EQ(j.step, 17);
  EXPECT_EQ(j.speed_override, 10000);
}

TEST(HsesPacket, JobNameOfThirtyTwoCharactersIsTerminated) {
  std::vector<std::uint8_t> bytes = kJobAnswerYrcom;
  for (int i = 0; i < 32; ++i) bytes[32 + i] = static_cast<std::uint8_t>('A' + i % 26);
  HsesAnswer a;
  ASSERT_EQ(Decode(bytes, HsesJobRequest(11), &a), HsesDecodeStatus::kOk);
  HsesJobInfo j;
  ASSERT_EQ(DecodeHsesJobInfo(a, &j), HsesDecodeStatus::kOk);
  EXPECT_EQ(std::strlen(j.name.data()), 32u);
}

TEST(HsesPacket, ControllerErrorsOfBothLayoutsGiveStatusAndAddedStatus) {
  for (const auto* bytes : {&kRb2ErrorAnswerYrcom, &kRb2ErrorAnswerManual}) {
    HsesAnswer a;
    ASSERT_EQ(Decode(*bytes, HsesPositionRequest(8, 2), &a), HsesDecodeStatus::kControllerError);
    EXPECT_EQ(a.status, 0x1f);
    EXPECT_EQ(a.added_status_size, 1);
    EXPECT_EQ(a.added_status, 0xA001);
    EXPECT_STREQ(HsesAddedStatusText(a.added_status), "instance error");
    EXPECT_EQ(a.data_size, 0u);
  }
}

TEST(HsesPacket, UnknownCodesHaveAClearText) {
  EXPECT_STREQ(HsesStatusText(0x08), "requested command is not defined");
  EXPECT_STREQ(HsesStatusText(0x77), "unknown status");
  EXPECT_STREQ(HsesAddedStatusText(0x1234), "unknown added status");
  EXPECT_STREQ(HsesDecodeStatusName(HsesDecodeStatus::kWrongRequestId), "wrong_request_id");
}

// ---- malformed answers: a named status, the output untouched ------------------------------------

struct Malformed {
  const char* what;
  std::vector<std::uint8_t> bytes;
  HsesDecodeStatus expected;
};

std::vector<Malformed> MalformedAnswers() {
  const std::vector<std::uint8_t>& good = kRb1PositionAnswerManual;
  auto with = [&](std::size_t at, std::uint8_t v) {
    auto b = good;
    b[at] = v;
    return b;
  };
  std::vector<Malformed> out;
  out.push_back({"empty", {}, HsesDecodeStatus::kTooShort});
  out.push_back({"31 bytes", std::vector<std::uint8_t>(good.begin(), good.begin() + 31), HsesDecodeStatus::kTooShort});
  out.push_back({"magic YERD", with(3, 'D'), HsesDecodeStatus::kBadMagic});
  out.push_back({"header size 33", with(4, 33), HsesDecodeStatus::kBadHeaderSize});
  out.push_back({"data size 53, 52 sent", with(6, 53), HsesDecodeStatus::kBadDataSize});
  out.push_back({"data size 51, 52 sent", with(6, 51), HsesDecodeStatus::kBadDataSize});
  out.push_back({"truncated data", std::vector<std::uint8_t>(good.begin(), good.end() - 4), HsesDecodeStatus::kBadDataSize});
  auto huge = good;
  huge[6] = 0xe0;  // 480: above the 479-byte limit, whatever was sent
  huge[7] = 0x01;
  huge.resize(32 + 480, 0);
  out.push_back({"data size 480", huge, HsesDecodeStatus::kBadDataSize});
  out.push_back({"a request (ACK 0)", with(10, 0), HsesDecodeStatus::kNotAnAnswer});
  out.push_back({"file division", with(9, 2), HsesDecodeStatus::kWrongDivision});
  out.push_back({"request id 8", with(11, 8), HsesDecodeStatus::kWrongRequestId});
  out.push_back({"service 0x82", with(24, 0x82), HsesDecodeStatus::kWrongCommand});
  out.push_back({"a request echoed back", kRb1PositionRequestId7, HsesDecodeStatus::kNotAnAnswer});
  return out;
}

TEST(HsesPacket, MalformedAnswersGiveANamedStatusAndLeaveTheOutputUntouched) {
  const HsesRequest req = HsesPositionRequest(7, 1);
  for (const Malformed& m : MalformedAnswers()) {
    HsesAnswer a;
    a.request_id = 0xee;
    a.added_status = 0xbeef;
    EXPECT_EQ(Decode(m.bytes, req, &a), m.expected) << m.what;
    EXPECT_EQ(a.request_id, 0xee) << m.what;
    EXPECT_EQ(a.added_status, 0xbeef) << m.what;
  }
}

TEST(HsesPacket, AnswerToAnotherCommandIsRejected) {
  HsesAnswer a;
  // yrcom's status answer (command echo 0x72) read as the answer to a position request with its id.
  auto bytes = kStatusAnswerYrcom;
  bytes[11] = 7;
  EXPECT_EQ(Decode(bytes, HsesPositionRequest(7, 1), &a), HsesDecodeStatus::kWrongCommand);
}

TEST(HsesPacket, BadPayloadsAreNamed) {
  HsesAnswer a;
  const HsesRequest req = HsesPositionRequest(7, 1);
  ASSERT_EQ(Decode(kRb1PositionAnswerManual, req, &a), HsesDecodeStatus::kOk);
  HsesPosition p;
  p.tool = -7;
  HsesAnswer shorter = a;
  shorter.data_size = 20 + 4 * 5;  // five axes of a six-axis robot
  EXPECT_EQ(DecodeHsesPosition(shorter, 6, &p), HsesDecodeStatus::kBadPayload);
  EXPECT_EQ(DecodeHsesPosition(shorter, 2, &p), HsesDecodeStatus::kOk) << "enough for the station";
  EXPECT_EQ(p.axes[5], 0) << "axes past the data part read 0";
  auto cartesian = kRb1PositionAnswerManual;
  cartesian[32] = 16;  // data type 16: a base-frame cartesian record
  ASSERT_EQ(Decode(cartesian, req, &a), HsesDecodeStatus::kOk);
  p.tool = -7;
  EXPECT_EQ(DecodeHsesPosition(a, 6, &p), HsesDecodeStatus::kBadPayload);
  EXPECT_EQ(p.tool, -7);
  HsesAnswer empty;
  HsesStatusWords s{1, 2};
  EXPECT_EQ(DecodeHsesStatus(empty, &s), HsesDecodeStatus::kBadPayload);
  EXPECT_EQ(s.data1, 1u);
  HsesJobInfo j;
  EXPECT_EQ(DecodeHsesJobInfo(empty, &j), HsesDecodeStatus::kBadPayload);
}

TEST(HsesPacket, RandomBytesNeverCrashAndNeverDecodeAsAnotherRequestsAnswer) {
  // Every single-byte corruption of a good answer either decodes (a value byte) or names a status.
  const HsesRequest req = HsesPositionRequest(7, 1);
  const std::vector<std::uint8_t>& good = kRb1PositionAnswerManual;
  for (std::size_t i = 0; i < good.size(); ++i) {
    for (int v : {0x00, 0x5a, 0xff}) {
      auto b = good;
      b[i] = static_cast<std::uint8_t>(v);
      HsesAnswer a;
      const HsesDecodeStatus s = Decode(b, req, &a);
      if (s == HsesDecodeStatus::kOk) {
        EXPECT_EQ(a.request_id, 7) << "byte " << i;
        HsesPosition p;
        (void)DecodeHsesPosition(a, 6, &p);
      }
    }
  }
}

}  // namespace
}  // namespace arcloop
