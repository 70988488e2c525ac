// Tests of TridiagonalBoxQp (tridiagonal_box_qp.h): the QP's KKT conditions on random M-matrices, the
// same answer from the worst start, a one-iteration warm start, and an indefinite Hessian reported.
#include "arcloop/optimizer/tridiagonal_box_qp.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

namespace arcloop {
namespace {

TEST(TridiagonalBoxQp, SatisfiesTheQpKktConditions) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int n : {1, 2, 5, 100, 2000}) {
    for (double beta : {0.0, 0.5, 50.0}) {
      Eigen::VectorXd diag(n), off = Eigen::VectorXd::Constant(std::max(1, n - 1), -2.0 * beta), g(n), lo(n),
          hi(n), p(n);
      for (int k = 0; k < n; ++k) {
        const double deg = (k > 0) + (k + 1 < n);
        diag[k] = 2.0 * beta * deg + 0.1 + std::abs(u(rng));
        g[k] = 3.0 * u(rng);
        lo[k] = -std::abs(u(rng));
        hi[k] = std::abs(u(rng));
      }
      Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1> state = Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1>::Zero(n);
      TridiagonalBoxQp qp(n);
      const auto res = qp.Solve(diag, off, g, lo, hi, 200, state, p);
      ASSERT_TRUE(res.converged);
      // KKT: z = H p + g; free -> z = 0, at lower -> z >= 0, at upper -> z <= 0.
      for (int k = 0; k < n; ++k) {
        double z = g[k] + diag[k] * p[k];
        if (k > 0) z += off[k - 1] * p[k - 1];
        if (k + 1 < n) z += off[k] * p[k + 1];
        ASSERT_GE(p[k], lo[k]);
        ASSERT_LE(p[k], hi[k]);
        if (state[k] == 0) {
          EXPECT_NEAR(z, 0.0, 1e-10);
        }
        if (state[k] < 0) { EXPECT_EQ(p[k], lo[k]); EXPECT_GE(z, -1e-12); }
        if (state[k] > 0) { EXPECT_EQ(p[k], hi[k]); EXPECT_LE(z, 1e-12); }
      }
      // From the worst guess (everything at its lower bound) the same answer comes out.
      Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1> bad = Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1>::Constant(n, -1);
      Eigen::VectorXd p2(n);
      const auto res2 = qp.Solve(diag, off, g, lo, hi, 400, bad, p2);
      ASSERT_TRUE(res2.converged);
      EXPECT_LT((p2 - p).lpNorm<Eigen::Infinity>(), 1e-9);
      EXPECT_EQ(bad, state);
      // Warm start from the answer: one iteration, no change.
      const auto again = qp.Solve(diag, off, g, lo, hi, 200, state, p);
      EXPECT_EQ(again.iterations, 1);
      EXPECT_EQ(again.bound_changes, 0);
    }
  }
}

TEST(TridiagonalBoxQp, ReportsAnIndefiniteFreeBlock) {
  // H = [[1, -2], [-2, 1]] has eigenvalues -1 and 3: with both bounds free the second pivot is negative.
  const Eigen::VectorXd diag = Eigen::VectorXd::Constant(2, 1.0), off = Eigen::VectorXd::Constant(1, -2.0);
  const Eigen::VectorXd g = Eigen::VectorXd::Zero(2), lo = Eigen::VectorXd::Constant(2, -1.0),
                        hi = Eigen::VectorXd::Constant(2, 1.0);
  TridiagonalBoxQp qp(2);
  TridiagonalBoxQp::ActiveSet state = TridiagonalBoxQp::ActiveSet::Zero(2);
  Eigen::VectorXd p(2);
  const TridiagonalBoxQp::Result res = qp.Solve(diag, off, g, lo, hi, 200, state, p);
  EXPECT_FALSE(res.converged);
  EXPECT_FALSE(res.positive_pivots);
  EXPECT_EQ(res.interior_point_iterations, 0);  // no crossover on an indefinite block
  EXPECT_THROW(TridiagonalBoxQp(0), std::invalid_argument);
}

}  // namespace
}  // namespace arcloop
