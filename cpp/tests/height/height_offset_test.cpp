#include "arcloop/height/height_offset.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

Eigen::VectorXd Vec(std::initializer_list<double> v) {
  Eigen::VectorXd out(static_cast<Eigen::Index>(v.size()));
  Eigen::Index i = 0;
  for (double x : v) out[i++] = x;
  return out;
}

TEST(HeightOffset, OddCountIsTheMiddleDifference) {
  // differences 0.5, -0.25, 2.0 -> sorted -0.25, 0.5, 2.0 -> median 0.5; |d - 0.5| = 0, 0.75, 1.5 -> MAD 0.75
  const auto c = CalibrateHeightOffset(Vec({10.5, 19.75, 32.0}), Vec({10.0, 20.0, 30.0}));
  ASSERT_TRUE(c.ok);
  EXPECT_DOUBLE_EQ(c.offset_mm, 0.5);
  EXPECT_DOUBLE_EQ(c.spread_mm, 1.4826 * 0.75);
  EXPECT_EQ(c.segments, 3);
}

TEST(HeightOffset, EvenCountIsTheMeanOfTheTwoMiddleDifferences) {
  // differences 1, 4, 2, 3 -> median (2 + 3) / 2 = 2.5 (numpy.median); |d - 2.5| = 1.5, 1.5, 0.5, 0.5 -> MAD 1.0
  const auto c = CalibrateHeightOffset(Vec({5.0, 8.0, 6.0, 7.0}), Vec({4.0, 4.0, 4.0, 4.0}));
  ASSERT_TRUE(c.ok);
  EXPECT_DOUBLE_EQ(c.offset_mm, 2.5);
  EXPECT_DOUBLE_EQ(c.spread_mm, 1.4826);
  EXPECT_EQ(c.segments, 4);
}

TEST(HeightOffset, MissingHeightsOnEitherSideAreSkipped) {
  // kept: segments 0, 3, 4, 6 -> differences 1.0, -1.0, 0.25, 3.0 -> median (0.25 + 1.0) / 2 = 0.625
  const double inf = std::numeric_limits<double>::infinity();
  const auto c = CalibrateHeightOffset(Vec({5.0, kNaN, 6.0, 3.0, 4.25, inf, 7.0}),
                                       Vec({4.0, 4.0, kNaN, 4.0, 4.0, 4.0, 4.0}));
  ASSERT_TRUE(c.ok);
  EXPECT_DOUBLE_EQ(c.offset_mm, 0.625);
  EXPECT_EQ(c.segments, 4);
}

TEST(HeightOffset, TooFewReadingsIsNotOkAndZero) {
  const auto c = CalibrateHeightOffset(Vec({5.0, kNaN, 6.0, kNaN}), Vec({4.0, 4.0, 4.0, 4.0}));
  EXPECT_FALSE(c.ok);
  EXPECT_EQ(c.offset_mm, 0.0);
  EXPECT_EQ(c.segments, 2);
  // min_segments decides: the same two readings are enough when 2 are asked for
  const auto two = CalibrateHeightOffset(Vec({5.0, kNaN, 6.0, kNaN}), Vec({4.0, 4.0, 4.0, 4.0}), 2);
  ASSERT_TRUE(two.ok);
  EXPECT_DOUBLE_EQ(two.offset_mm, 1.5);
  EXPECT_FALSE(CalibrateHeightOffset(Eigen::VectorXd(0), Eigen::VectorXd(0)).ok);
}

TEST(HeightOffset, OneBadSegmentDoesNotMoveTheOffset) {
  // A base layer of 48 segments 0.7 mm high with 0.05 mm noise, one wild reading, one missing.
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.05);
  Eigen::VectorXd planned = Eigen::VectorXd::Constant(48, 4.0), measured(48);
  for (int s = 0; s < 48; ++s) measured[s] = 4.0 + 0.7 + noise(rng);
  measured[5] = 40.0;
  measured[6] = kNaN;
  const auto c = CalibrateHeightOffset(measured, planned);
  ASSERT_TRUE(c.ok);
  EXPECT_NEAR(c.offset_mm, 0.7, 0.03);
  EXPECT_NEAR(c.spread_mm, 0.05, 0.03);
  EXPECT_EQ(c.segments, 47);
}

TEST(HeightOffset, RejectsMismatchedInputs) {
  EXPECT_THROW(CalibrateHeightOffset(Vec({1.0, 2.0, 3.0}), Vec({1.0, 2.0})), InvalidArgument);
  EXPECT_THROW(CalibrateHeightOffset(Vec({1.0, 2.0, 3.0}), Vec({1.0, 2.0, 3.0}), 0), InvalidArgument);
}

}  // namespace
}  // namespace arcloop
