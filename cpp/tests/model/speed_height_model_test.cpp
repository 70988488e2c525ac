// The process model against its closed form and docs/process.md's numbers, and the robust fit on
// the real cold calibration (fixtures/rpi_bent_tube/cold_calibration.csv).
#include "arcloop/model/speed_height_model.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

void ReadCalibration(Eigen::VectorXd* v, Eigen::VectorXd* dh) {
  std::ifstream in(std::string(ARCLOOP_TEST_DATA_DIR) + "/rpi_bent_tube/cold_calibration.csv");
  ASSERT_TRUE(in.good());
  std::string line;
  std::getline(in, line);  // header
  std::vector<double> vs, hs;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::stringstream ss(line);
    std::string a, b;
    std::getline(ss, a, ',');
    std::getline(ss, b, ',');
    vs.push_back(std::stod(a));
    hs.push_back(std::stod(b));
  }
  *v = Eigen::Map<Eigen::VectorXd>(vs.data(), static_cast<Eigen::Index>(vs.size()));
  *dh = Eigen::Map<Eigen::VectorXd>(hs.data(), static_cast<Eigen::Index>(hs.size()));
}

TEST(SpeedHeightModel, MatchesTheDesignNumbers) {
  const SpeedHeightModel hot(-0.3700, 1.215), cold(-0.4619, 1.647);
  // docs/process.md, demonstration part: dh_max = 1.859 (hot at 5 mm/s), dh_min = 1.486 (cold at 15 mm/s).
  EXPECT_NEAR(hot.height(5.0), 1.859, 2e-3);  // a, b are given to 3-4 digits
  EXPECT_NEAR(cold.height(15.0), 1.486, 2e-3);
  // The issue: hot reaches the envelope at about 5..9.15 mm/s, cold at about 9.2..15 mm/s.
  EXPECT_NEAR(hot.speed(1.486), 9.15, 0.02);
  EXPECT_NEAR(cold.speed(1.859), 9.2, 0.05);
  // Closed form: exp(b) v^a.
  EXPECT_DOUBLE_EQ(cold.height(7.0), std::exp(1.647) * std::pow(7.0, -0.4619));
  const Eigen::Vector2d bounds = hot.HeightBounds(3.0, 17.0);
  EXPECT_DOUBLE_EQ(bounds[0], hot.height(17.0));
  EXPECT_DOUBLE_EQ(bounds[1], hot.height(3.0));
}

TEST(SpeedHeightModel, SpeedInvertsHeightAndTheDerivativeIsRight) {
  const SpeedHeightModel m(-0.4619, 1.647);
  Eigen::VectorXd v = Eigen::VectorXd::LinSpaced(50, 2.0, 25.0);
  const Eigen::VectorXd back = m.speed(m.height(v));
  EXPECT_LT((back - v).cwiseAbs().maxCoeff(), 1e-12);
  for (double x : {3.0, 9.0, 17.0}) {
    const double h = 1e-6;
    EXPECT_NEAR(m.height_derivative(x), (m.height(x + h) - m.height(x - h)) / (2 * h), 1e-8);
  }
  EXPECT_TRUE(std::isnan(m.height(0.0)));
  EXPECT_TRUE(std::isnan(m.speed(-1.0)));
}

TEST(SpeedHeightModel, RejectsBadParameters) {
  EXPECT_THROW(SpeedHeightModel(0.1, 1.0), InvalidArgument);
  EXPECT_THROW(SpeedHeightModel(-0.3, NAN), InvalidArgument);
  const SpeedHeightModel m(-0.4, 1.0);
  EXPECT_THROW(m.HeightBounds(5.0, 3.0), InvalidArgument);
  EXPECT_THROW(m.HeightBounds(0.0, 3.0), InvalidArgument);
}

TEST(SpeedHeightFit, RobustFitOnTheRealColdCalibration) {
  Eigen::VectorXd v, dh;
  ReadCalibration(&v, &dh);
  ASSERT_EQ(v.size(), 18);
  const SpeedHeightFit fit = FitSpeedHeight(v, dh);
  // It finds the failed bead (row 17: 5 mm/s -> 0.16 mm) and the 4 mm/s -> 4.03 mm outlier by itself.
  EXPECT_EQ(fit.outliers, (std::vector<int>{0, 17}));
  EXPECT_EQ(fit.n_used, 16);
  // The lab's hand-picked fit (a = -0.4619, b = 1.647) is within one standard error.
  EXPECT_LT(std::abs(fit.model.a() - -0.4619), fit.a_stderr);
  EXPECT_LT(std::abs(fit.model.b() - 1.647), fit.b_stderr);
  EXPECT_GT(fit.r2, 0.9);
  // Plain least squares on all 18 is dragged far off by the failed bead.
  const SpeedHeightFit ols = FitSpeedHeightOls(v, dh);
  EXPECT_GT(ols.model.a(), -0.25);
  EXPECT_TRUE(ols.outliers.empty());
  // OLS on the robust fit's subset reproduces it.
  const SpeedHeightFit sub = FitSpeedHeightOls(v, dh, fit.used);
  EXPECT_DOUBLE_EQ(sub.model.a(), fit.model.a());
  EXPECT_EQ(sub.outliers, fit.outliers);
}

TEST(SpeedHeightFit, OlsMatchesTheNormalEquations) {
  std::mt19937 rng(1);
  std::normal_distribution<double> noise(0.0, 0.05);
  const int n = 30;
  Eigen::VectorXd v(n), dh(n);
  for (int i = 0; i < n; ++i) {
    v[i] = 3.0 + 0.5 * i;
    dh[i] = std::exp(-0.37 * std::log(v[i]) + 1.215 + noise(rng));
  }
  const SpeedHeightFit fit = FitSpeedHeightOls(v, dh);
  Eigen::MatrixXd A(n, 2);
  A.col(0) = v.array().log().matrix();
  A.col(1).setOnes();
  const Eigen::VectorXd y = dh.array().log().matrix();
  const Eigen::Vector2d c = A.colPivHouseholderQr().solve(y);
  EXPECT_NEAR(fit.model.a(), c[0], 1e-12);
  EXPECT_NEAR(fit.model.b(), c[1], 1e-12);
  const double s2 = (y - A * c).squaredNorm() / (n - 2);
  const Eigen::Matrix2d cov = s2 * (A.transpose() * A).inverse();
  EXPECT_NEAR(fit.a_stderr, std::sqrt(cov(0, 0)), 1e-12);
  EXPECT_NEAR(fit.b_stderr, std::sqrt(cov(1, 1)), 1e-12);
  EXPECT_NEAR(fit.r2, 1.0 - (y - A * c).squaredNorm() / (y.array() - y.mean()).square().sum(), 1e-12);
}

TEST(SpeedHeightFit, RobustFitRecoversAModelFromDataWithGrossOutliers) {
  const int n = 20;
  Eigen::VectorXd v(n), dh(n);
  std::mt19937 rng(4);
  std::normal_distribution<double> noise(0.0, 0.01);
  for (int i = 0; i < n; ++i) {
    v[i] = 3.0 + i;
    dh[i] = std::exp(-0.45 * std::log(v[i]) + 1.6 + noise(rng));
  }
  dh[3] *= 3.0;
  dh[11] *= 0.2;
  const SpeedHeightFit fit = FitSpeedHeight(v, dh);
  EXPECT_EQ(fit.outliers, (std::vector<int>{3, 11}));
  EXPECT_NEAR(fit.model.a(), -0.45, 3 * fit.a_stderr + 1e-3);
}

// Above max_exact_points the starting line comes from a sample: on 40% gross outliers the fit on a
// large set finds the same inliers as the exact repeated median and the same final line.
TEST(SpeedHeightFit, ALargeSetStartsFromASampleAndEndsWhereTheExactStartEnds) {
  const int n = 6000;
  Eigen::VectorXd v(n), dh(n);
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> speed(3.0, 17.0), gross(0.2, 3.0), u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.02);
  for (int i = 0; i < n; ++i) {
    v[i] = speed(rng);
    dh[i] = std::exp(-0.45 * std::log(v[i]) + 1.6 + noise(rng)) * (u(rng) < 0.4 ? gross(rng) : 1.0);
  }
  SpeedHeightFitOptions sampled;
  sampled.max_exact_points = 500;
  SpeedHeightFitOptions exact;
  exact.max_exact_points = n;
  const SpeedHeightFit a = FitSpeedHeight(v, dh, sampled);
  const SpeedHeightFit b = FitSpeedHeight(v, dh, exact);
  EXPECT_NEAR(a.model.a(), -0.45, 0.01);
  EXPECT_NEAR(a.model.a(), b.model.a(), 1e-3);
  EXPECT_NEAR(a.model.b(), b.model.b(), 1e-3);
  // the same points rejected, give or take a few on the threshold's edge
  EXPECT_NEAR(static_cast<double>(a.n_used), static_cast<double>(b.n_used), 0.002 * n);
  SpeedHeightFitOptions bad;
  bad.max_exact_points = 2;
  EXPECT_THROW(FitSpeedHeight(v, dh, bad), InvalidArgument);
}

TEST(SpeedHeightFit, BadInputNamesTheProblem) {
  Eigen::VectorXd v(3), dh(3);
  v << 5, 10, 15;
  dh << 2, 1.5, 1.3;
  EXPECT_THROW(FitSpeedHeight(v, Eigen::VectorXd::Ones(2)), InvalidArgument);
  Eigen::VectorXd bad = dh;
  bad[1] = -1;
  try {
    FitSpeedHeight(v, bad);
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("row 1"), std::string::npos) << e.what();
  }
  EXPECT_THROW(FitSpeedHeightOls(Eigen::VectorXd::Constant(3, 5.0), dh), InvalidArgument);  // one speed
  Eigen::VectorXd rising(3);
  rising << 1, 2, 3;
  EXPECT_THROW(FitSpeedHeightOls(v, rising), InvalidArgument);  // a > 0
  EXPECT_THROW(FitSpeedHeightOls(v, dh, {0, 1, 7}), InvalidArgument);
}

}  // namespace
}  // namespace arcloop
