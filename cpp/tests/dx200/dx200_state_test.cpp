#include "arcloop/dx200/dx200_state.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

namespace arcloop {
namespace {

// Builds a packet by hand from 34 words, little-endian, independent of the encoder.
std::vector<std::uint8_t> Packet(const std::vector<std::int32_t>& words) {
  std::vector<std::uint8_t> out;
  for (std::int32_t w : words) {
    std::uint32_t u;
    std::memcpy(&u, &w, 4);
    for (int b = 0; b < 4; ++b) out.push_back(static_cast<std::uint8_t>((u >> (8 * b)) & 0xff));
  }
  return out;
}

TEST(Dx200State, DecodesEveryFieldAtItsDocumentedWord) {
  std::vector<std::int32_t> w(34);
  for (int i = 0; i < 34; ++i) w[i] = (i + 1) * 1000 * (i % 2 ? -1 : 1);
  w[16] = kDx200Running | kDx200ServoOn;
  const auto bytes = Packet(w);
  Dx200State s;
  ASSERT_EQ(DecodeDx200State(bytes.data(), bytes.size(), &s), Dx200DecodeStatus::kOk);
  EXPECT_EQ(s.clock, w[0]);
  EXPECT_EQ(s.reserved1, w[1]);
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(s.robot1_pulses(i), w[2 + i]);
    EXPECT_EQ(s.robot2_pulses(i), w[8 + i]);
    EXPECT_EQ(s.robot1_deg_e4(i), w[20 + i]);
    EXPECT_EQ(s.robot2_deg_e4(i), w[26 + i]);
  }
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(s.station_pulses(i), w[14 + i]);
    EXPECT_EQ(s.station_deg_e4(i), w[32 + i]);
  }
  EXPECT_TRUE(s.running());
  EXPECT_TRUE(s.servo_on());
  EXPECT_FALSE(s.Has(kDx200Hold));
  EXPECT_EQ(s.job_line, w[18]);
  EXPECT_EQ(s.job_step, w[19]);
  EXPECT_EQ(s.reserved17, w[17]);
}

TEST(Dx200State, RejectsWrongSizesWithoutTouchingTheState) {
  std::vector<std::uint8_t> bytes(135, 0xff);
  Dx200State s;
  s.job_line = 7;
  EXPECT_EQ(DecodeDx200State(bytes.data(), bytes.size(), &s), Dx200DecodeStatus::kWrongSize);
  bytes.resize(137, 0xff);
  EXPECT_EQ(DecodeDx200State(bytes.data(), bytes.size(), &s), Dx200DecodeStatus::kWrongSize);
  EXPECT_EQ(DecodeDx200State(nullptr, 136, &s), Dx200DecodeStatus::kWrongSize);
  EXPECT_EQ(s.job_line, 7);
}

TEST(Dx200State, EncodeDecodeRoundTripsRandomPackets) {
  std::mt19937 rng(42);
  std::uniform_int_distribution<std::int32_t> dist(INT32_MIN, INT32_MAX);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<std::int32_t> w(34);
    for (auto& x : w) x = dist(rng);
    const auto bytes = Packet(w);
    Dx200State s;
    ASSERT_EQ(DecodeDx200State(bytes.data(), bytes.size(), &s), Dx200DecodeStatus::kOk);
    const auto again = EncodeDx200State(s);
    ASSERT_EQ(0, std::memcmp(again.data(), bytes.data(), bytes.size())) << "trial " << trial;
  }
}

TEST(Dx200State, DegreeWordsConvertToRadians) {
  Dx200State s;
  s.robot1_deg_e4 << 900000, -450000, 10000, 0, 1, -1;  // 90, -45, 1, 0, 1e-4, -1e-4 deg
  s.station_deg_e4 << 1800000, -3600000;
  const Vector6d q = s.Robot1Rad();
  EXPECT_NEAR(q(0), M_PI / 2, 1e-12);
  EXPECT_NEAR(q(1), -M_PI / 4, 1e-12);
  EXPECT_NEAR(q(2), M_PI / 180, 1e-12);
  EXPECT_NEAR(q(4), 1e-4 * M_PI / 180, 1e-15);
  EXPECT_NEAR(s.StationRad()(0), M_PI, 1e-12);
  EXPECT_NEAR(s.StationRad()(1), -2 * M_PI, 1e-12);
}

TEST(Dx200State, FromRadRoundsToNearestTiesToEvenAndSaturates) {
  Dx200PulsesPerDegree ppd = Dx200PulsesPerDegree::Constant(100.0);
  Vector6d r1 = Vector6d::Zero();
  Vector6d r2 = Vector6d::Zero();
  Eigen::Vector2d st = Eigen::Vector2d::Zero();
  const double deg = M_PI / 180.0;
  // 0.125 deg: 12.5 pulses (a tie: to 12), 1250 0.0001 deg; -0.375 deg: -37.5 pulses (to -38)
  r1 << 0.125 * deg, -0.375 * deg, 90.0 * deg, 0.0, 1e9, -1e9;
  r2 << 0.00005 * deg, 0.00015 * deg, 0, 0, 0, 0;          // 0.5 and 1.5 of 0.0001 deg: ties to 0 and 2
  st << 180.0 * deg, std::nan("");
  const Dx200State s = Dx200StateFromRad(1.2345, r1, r2, st, kDx200Running | kDx200ServoOn, 17, 4, ppd);
  EXPECT_EQ(s.clock, 1234);   // 1234.5 ms: a tie, to the even 1234
  EXPECT_EQ(s.robot1_pulses(0), 12);
  EXPECT_EQ(s.robot1_pulses(1), -38);
  EXPECT_EQ(s.robot1_pulses(2), 9000);
  EXPECT_EQ(s.robot1_deg_e4(0), 1250);
  EXPECT_EQ(s.robot1_deg_e4(2), 900000);
  EXPECT_EQ(s.robot1_pulses(4), std::numeric_limits<std::int32_t>::max());   // saturated, not wrapped
  EXPECT_EQ(s.robot1_pulses(5), std::numeric_limits<std::int32_t>::min());
  EXPECT_EQ(s.robot2_deg_e4(0), 0);
  EXPECT_EQ(s.robot2_deg_e4(1), 2);
  EXPECT_EQ(s.station_pulses(0), 18000);
  EXPECT_EQ(s.station_pulses(1), std::numeric_limits<std::int32_t>::min());  // NaN
  EXPECT_EQ(s.flags, static_cast<std::uint32_t>(kDx200Running | kDx200ServoOn));
  EXPECT_EQ(s.job_line, 17);
  EXPECT_EQ(s.job_step, 4);
  // the ms count past 2^31 keeps its low 31 bits (the controller's word wraps)
  EXPECT_EQ(Dx200StateFromRad(2147483.648 + 1.0, r1, r2, st, 0, 0, 0, ppd).clock, 1000);
}

}  // namespace
}  // namespace arcloop
