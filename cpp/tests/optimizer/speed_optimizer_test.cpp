// Tests of the speed-profile optimizer against independent references: a separately written objective
// and gradient (support/speed_problems.h), finite differences, the closed-form inverse, NLopt (LD_LBFGS),
// and the KKT conditions. The NLopt path itself: nlopt_speed_solver_test.cpp.
#include "arcloop/optimizer/speed_optimizer.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <new>
#include <random>
#include <vector>

#include "arcloop/util/throw.h"
#include "../support/speed_problems.h"

// Allocation counter for the real-time claim (Solve() allocates nothing): malloc is interposed (glibc)
// and counts calls made while g_count_allocations is set. operator new and Eigen both allocate through it.
extern "C" void* __libc_malloc(std::size_t size);
namespace {
std::atomic<bool> g_count_allocations{false};
std::atomic<long> g_allocations{0};
}  // namespace
extern "C" void* malloc(std::size_t size) noexcept {
  if (g_count_allocations.load(std::memory_order_relaxed)) g_allocations.fetch_add(1);
  return __libc_malloc(size);
}

namespace arcloop {
namespace {

using namespace arcloop::testing;  // NOLINT(build/namespaces): the test instances

TEST(SpeedOptimizer, GradientMatchesFiniteDifferences) {
  std::mt19937 rng(7);
  SpeedProblem p = MakeInstance(9, kCold, 0.7, 1.2, 2.8, rng);
  p.alpha = 0.3;
  p.v_prev = Eigen::VectorXd::Constant(9, 8.0);
  p.weights[3] = 0.0;
  p.weights[5] = 2.5;
  Eigen::VectorXd v = Eigen::VectorXd::LinSpaced(9, 4.0, 15.0);
  Eigen::VectorXd g(9), g_ref;
  const double F = SpeedObjectiveAndGradient(p, v, g);
  EXPECT_NEAR(F, ReferenceObjective(p, v, &g_ref), 1e-12 * (1.0 + std::abs(F)));
  EXPECT_NEAR(F, SpeedObjective(p, v), 1e-12 * (1.0 + std::abs(F)));
  for (int k = 0; k < 9; ++k) {
    const double h = 1e-6 * v[k];
    Eigen::VectorXd vp = v, vm = v;
    vp[k] += h;
    vm[k] -= h;
    const double fd = (ReferenceObjective(p, vp) - ReferenceObjective(p, vm)) / (2.0 * h);
    EXPECT_NEAR(g[k], fd, 1e-6 * (1.0 + std::abs(fd))) << "k=" << k;
    EXPECT_NEAR(g[k], g_ref[k], 1e-12 * (1.0 + std::abs(fd))) << "k=" << k;
  }
}

TEST(SpeedOptimizer, KktHoldsOnRandomInstances) {
  std::mt19937 rng(20261213);
  int with_active = 0, with_free = 0, with_crossover = 0;
  for (const Case& c : Cases()) {
    SCOPED_TRACE(::testing::Message() << "n=" << c.n << " beta=" << c.beta << " active=" << c.active);
    SpeedProblem p = MakeCase(c, rng);
    SpeedOptimizer opt(c.n);
    SpeedSolution sol(c.n);
    const SpeedSolveStatus st = opt.Solve(p, &sol);
    EXPECT_EQ(st, SpeedSolveStatus::kSolved) << ToString(st) << " it=" << sol.info.iterations << " qp=" << sol.info.qp_iterations << " fb=" << sol.info.hessian_fallbacks << " kkt=" << sol.info.kkt_residual;
    EXPECT_TRUE(sol.converged());
    ExpectWithinBounds(p, sol.v);
    const double kkt = ReferenceKkt(p, sol.v);
    EXPECT_LE(kkt, 1e-8);
    EXPECT_LE(sol.info.kkt_residual, 1e-8);
    EXPECT_NEAR(sol.info.objective, ReferenceObjective(p, sol.v), 1e-10 * (1.0 + sol.info.objective));
    // The reported active set is exactly the set of segments on a bound.
    for (int k = 0; k < c.n; ++k) {
      EXPECT_EQ(sol.active[k] == -1, sol.v[k] == p.v_min[k]);
      EXPECT_EQ(sol.active[k] == +1, sol.v[k] == p.v_max[k]);
    }
    const int n_active = static_cast<int>((sol.active.array() != 0).count());
    if (n_active > 0) ++with_active;
    if (n_active == 0) ++with_free;
    if (sol.info.interior_point_iterations > 0) ++with_crossover;
  }
  // The strongly smoothed cold starts exercise the interior-point crossover of the QP.
  EXPECT_GT(with_crossover, 0);
  // The instance set really covers both regimes.
  EXPECT_GT(with_active, 10);
  EXPECT_GT(with_free, 10);
}

TEST(SpeedOptimizer, BetaZeroInactiveBoundsIsTheClosedFormInverse) {
  std::mt19937 rng(5);
  for (Model m : {kHot, kCold}) {
    for (int n : {2, 48, 1000}) {
      SpeedProblem p = MakeInstance(n, m, 0.0, m.a == kHot.a ? 1.3 : 1.5, m.a == kHot.a ? 2.1 : 2.9, rng, 0.02);
      // A start far from the answer (the default start would already be the closed form).
      const Eigen::VectorXd v0 = Eigen::VectorXd::Constant(n, 16.0);
      SpeedOptimizer opt(n);
      SpeedSolution sol(n);
      ASSERT_EQ(opt.Solve(p, v0, &sol), SpeedSolveStatus::kSolved);
      for (int k = 0; k < n; ++k) {
        const double v_star = std::pow(p.dh_target[k] / std::exp(p.b), 1.0 / p.a);
        ASSERT_GT(v_star, 3.0);
        ASSERT_LT(v_star, 17.0);
        EXPECT_NEAR(sol.v[k], v_star, 1e-9 * v_star) << "k=" << k;
      }
      EXPECT_LT(sol.info.objective, 1e-16);
      EXPECT_EQ((sol.active.array() != 0).count(), 0);
    }
  }
}

TEST(SpeedOptimizer, BetaZeroClampsWhereTheTargetIsUnreachable) {
  SpeedProblem p(4);
  p.a = kHot.a;
  p.b = kHot.b;
  p.dh_target << 5.0, 1.6, 0.5, -1.0;  // too high, reachable, too low, negative
  SpeedOptimizer opt(4);
  SpeedSolution sol(4);
  ASSERT_EQ(opt.Solve(p, Eigen::VectorXd::Constant(4, 10.0), &sol), SpeedSolveStatus::kSolved);
  EXPECT_EQ(sol.v[0], 3.0);
  EXPECT_NEAR(sol.v[1], std::pow(1.6 / std::exp(p.b), 1.0 / p.a), 1e-9);
  EXPECT_EQ(sol.v[2], 17.0);
  EXPECT_EQ(sol.v[3], 17.0);
  EXPECT_EQ(sol.active[0], -1);
  EXPECT_EQ(sol.active[1], 0);
  EXPECT_EQ(sol.active[2], +1);
}

TEST(SpeedOptimizer, WarmStartGivesTheColdStartAnswer) {
  std::mt19937 rng(31);
  for (int n : {48, 500, 5000}) {
    SpeedProblem layer = MakeInstance(n, kHot, 0.11, 0.9, 2.5, rng, 0.1);
    SpeedOptimizer warm(n);
    SpeedSolution prev(n);
    ASSERT_EQ(warm.Solve(layer, &prev), SpeedSolveStatus::kSolved);
    // The next layer: a perturbed target; warm = previous answer + previous active set.
    std::normal_distribution<double> gauss(0.0, 0.05);
    for (int k = 0; k < n; ++k) layer.dh_target[k] += gauss(rng);
    SpeedSolution w(n), c(n);
    ASSERT_EQ(warm.Solve(layer, prev.v, &w), SpeedSolveStatus::kSolved);
    SpeedOptimizer cold(n);
    ASSERT_EQ(cold.Solve(layer, &c), SpeedSolveStatus::kSolved);
    EXPECT_LT((w.v - c.v).lpNorm<Eigen::Infinity>(), 1e-8);
    EXPECT_NEAR(w.info.objective, c.info.objective, 1e-12 * (1.0 + c.info.objective));
    EXPECT_EQ(w.active, c.active);
    EXPECT_GT((w.active.array() != 0).count(), 0);  // bounds are active in these instances
  }
}

TEST(SpeedOptimizer, PerSegmentBoundsWeightsAndAlpha) {
  std::mt19937 rng(77);
  const int n = 60;
  SpeedProblem p = MakeInstance(n, kCold, 0.5, 1.0, 3.3, rng, 0.1);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int k = 0; k < n; ++k) {
    p.v_min[k] = 3.0 + 3.0 * u(rng);
    p.v_max[k] = p.v_min[k] + 0.5 + 8.0 * u(rng);
    p.weights[k] = (k % 7 == 0) ? 0.0 : 0.5 + u(rng);
  }
  p.alpha = 0.05;
  p.v_prev = Eigen::VectorXd::Constant(n, 9.0);
  SpeedOptimizer opt(n);
  SpeedSolution sol(n);
  ASSERT_EQ(opt.Solve(p, &sol), SpeedSolveStatus::kSolved);
  ExpectWithinBounds(p, sol.v);
  EXPECT_LE(ReferenceKkt(p, sol.v), 1e-8);
  SpeedOptimizerSettings s;
  s.solver = SpeedSolverKind::kNloptLbfgs;
  SpeedOptimizer ref(n, s);
  SpeedSolution r(n);
  ref.Solve(p, &r);
  EXPECT_LE(sol.info.objective, r.info.objective + 1e-10);

  // A segment with weight 0 and no smoothing is free: the optimizer leaves its speed where alpha puts it.
  SpeedProblem q(3);
  q.dh_target << 1.6, 1.6, 1.6;
  q.weights << 1.0, 0.0, 1.0;
  q.alpha = 1e-3;
  q.v_prev << 5.0, 12.0, 5.0;
  SpeedOptimizer o3(3);
  SpeedSolution s3(3);
  ASSERT_EQ(o3.Solve(q, &s3), SpeedSolveStatus::kSolved);
  EXPECT_NEAR(s3.v[1], 12.0, 1e-8);
}

TEST(SpeedOptimizer, WeightZeroEverywhereWithSmoothingIsStillSolved) {
  SpeedProblem p(5);
  p.weights.setZero();
  p.beta = 1.0;
  SpeedOptimizer opt(5);
  SpeedSolution sol(5);
  Eigen::VectorXd v0(5);
  v0 << 3.0, 9.0, 4.0, 16.0, 8.0;
  ASSERT_EQ(opt.Solve(p, v0, &sol), SpeedSolveStatus::kSolved);
  // Any constant profile is optimal; the answer must be one (the spread is zero).
  EXPECT_LT(sol.v.maxCoeff() - sol.v.minCoeff(), 1e-8);
}

TEST(SpeedOptimizer, NeverLeavesTheBoundsAndReportsNonConvergence) {
  std::mt19937 rng(13);
  for (double beta : {0.0, 0.11, 1e3}) {
    SpeedProblem p = MakeInstance(200, kCold, beta, -2.0, 9.0, rng, 1.0);  // wild targets
    Eigen::VectorXd v0 = Eigen::VectorXd::LinSpaced(200, 0.01, 500.0);   // far outside the bounds
    SpeedOptimizerSettings s;
    s.max_iterations = 1;  // cannot converge in one step from here
    SpeedOptimizer opt(200, s);
    SpeedSolution sol(200);
    const SpeedSolveStatus st = opt.Solve(p, v0, &sol);
    ExpectWithinBounds(p, sol.v);
    EXPECT_EQ(st, SpeedSolveStatus::kMaxIterations) << ToString(st);
    EXPECT_FALSE(sol.converged());
    EXPECT_GT(sol.info.kkt_residual, s.kkt_tolerance);
    // The best point found is never worse than the (clamped) start.
    Eigen::VectorXd start = v0.cwiseMax(p.v_min).cwiseMin(p.v_max);
    EXPECT_LE(sol.info.objective, ReferenceObjective(p, start));
    // With the default limit the same problem is solved.
    opt.mutable_settings().max_iterations = 100;
    EXPECT_EQ(opt.Solve(p, v0, &sol), SpeedSolveStatus::kSolved);
    ExpectWithinBounds(p, sol.v);
  }
}

TEST(SpeedOptimizer, InvalidInputIsReportedNotThrown) {
  const int n = 4;
  auto base = [] {
    SpeedProblem p(n);
    p.dh_target.setConstant(1.6);
    return p;
  };
  struct Bad {
    const char* argument;
    void (*mutate)(SpeedProblem&);
  };
  const Bad bad[] = {
      {"dh_target", [](SpeedProblem& p) { p.dh_target[2] = std::nan(""); }},
      {"a", [](SpeedProblem& p) { p.a = 0.0; }},
      {"a", [](SpeedProblem& p) { p.a = 0.3; }},
      {"b", [](SpeedProblem& p) { p.b = INFINITY; }},
      {"beta", [](SpeedProblem& p) { p.beta = -1.0; }},
      {"alpha", [](SpeedProblem& p) { p.alpha = -0.1; }},
      {"weights", [](SpeedProblem& p) { p.weights[1] = -1.0; }},
      {"weights", [](SpeedProblem& p) { p.weights.resize(3); }},
      {"v_min", [](SpeedProblem& p) { p.v_min[0] = 0.0; }},
      {"v_min", [](SpeedProblem& p) { p.v_min[3] = 17.0; }},
      {"v_min", [](SpeedProblem& p) { p.v_min[3] = 18.0; }},
      {"v_max", [](SpeedProblem& p) { p.v_max[1] = NAN; }},
      {"v_prev", [](SpeedProblem& p) { p.alpha = 1.0; p.v_prev[0] = -3.0; }},
  };
  for (const Bad& b : bad) {
    SCOPED_TRACE(b.argument);
    SpeedProblem p = base();
    b.mutate(p);
    const SpeedProblemCheck c = CheckSpeedProblem(p);
    ASSERT_FALSE(c.ok());
    EXPECT_STREQ(c.argument, b.argument);
    SpeedOptimizer opt(n);
    SpeedSolution sol(n);
    EXPECT_EQ(opt.Solve(p, Eigen::VectorXd::Constant(n, 5.0), &sol), SpeedSolveStatus::kInvalidInput);
    EXPECT_FALSE(sol.converged());
  }
  // Empty input, wrong sizes, bad v0.
  SpeedProblem empty;
  EXPECT_STREQ(CheckSpeedProblem(empty).argument, "dh_target");
  SpeedProblem p = base();
  EXPECT_TRUE(CheckSpeedProblem(p).ok());
  Eigen::VectorXd v0 = Eigen::VectorXd::Constant(n, 5.0);
  v0[2] = -1.0;
  EXPECT_STREQ(CheckInitialSpeeds(p, v0).argument, "v0");
  SpeedOptimizer opt(n);
  SpeedSolution sol(n);
  EXPECT_EQ(opt.Solve(p, v0, &sol), SpeedSolveStatus::kInvalidInput);
  ExpectWithinBounds(p, sol.v);  // even then the returned speeds are feasible
  SpeedOptimizer other(n + 1);
  SpeedSolution sol5(n + 1);
  EXPECT_EQ(other.Solve(p, &sol5), SpeedSolveStatus::kInvalidInput);
  EXPECT_THROW(SpeedOptimizer(0), InvalidArgument);
}

TEST(SpeedOptimizer, SolveAllocatesNothing) {
  std::mt19937 rng(3);
  const int n = 500;
  SpeedProblem p = MakeInstance(n, kCold, 0.11, 0.9, 3.4, rng, 0.2);
  SpeedOptimizer opt(n);
  SpeedSolution sol(n);
  Eigen::VectorXd v0(n);
  DefaultInitialSpeeds(p, v0);
  // The counter works: an Eigen allocation is seen.
  g_allocations = 0;
  g_count_allocations = true;
  { Eigen::VectorXd scratch(n); scratch.setZero(); EXPECT_EQ(scratch.size(), n); }
  g_count_allocations = false;
  ASSERT_GT(g_allocations.load(), 0);
  g_allocations = 0;
  g_count_allocations = true;
  const SpeedSolveStatus st = opt.Solve(p, v0, &sol);
  const SpeedSolveStatus st2 = opt.Solve(p, &sol);
  g_count_allocations = false;
  EXPECT_EQ(st, SpeedSolveStatus::kSolved);
  EXPECT_EQ(st2, SpeedSolveStatus::kSolved);
  EXPECT_EQ(g_allocations.load(), 0);
}

}  // namespace
}  // namespace arcloop
