// Tests of the NLopt reference path (nlopt_speed_solver.h): called directly against the closed-form
// answer, with its status mapping, and through SpeedOptimizer against the active-set path.
#include "arcloop/optimizer/nlopt_speed_solver.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "../support/speed_problems.h"

namespace arcloop {
namespace {

using namespace arcloop::testing;  // NOLINT(build/namespaces): the test instances

TEST(NloptSpeedSolver, DirectCallFindsTheClosedFormInverseWithinTheBounds) {
  // beta = 0: each segment on its own; the answer is the inverse of the process model, clamped.
  SpeedProblem p(4);
  p.a = kHot.a;
  p.b = kHot.b;
  p.dh_target << 5.0, 1.6, 1.9, -1.0;  // too high (v_min), reachable, reachable, negative (v_max)
  SpeedOptimizerSettings settings;
  settings.solver = SpeedSolverKind::kNloptLbfgs;
  Eigen::VectorXd v = Eigen::VectorXd::Constant(4, 10.0), g(4);
  SpeedSolveInfo info;
  const SpeedSolveStatus st = SolveSpeedProblemWithNlopt(p, settings, v, g, &info);
  EXPECT_TRUE(st == SpeedSolveStatus::kSolved || st == SpeedSolveStatus::kSolvedInaccurate) << ToString(st);
  ExpectWithinBounds(p, v);
  EXPECT_EQ(v[0], 3.0);
  EXPECT_NEAR(v[1], std::pow(1.6 / std::exp(p.b), 1.0 / p.a), 1e-4);
  EXPECT_NEAR(v[2], std::pow(1.9 / std::exp(p.b), 1.0 / p.a), 1e-4);
  EXPECT_EQ(v[3], 17.0);
  // The info describes the returned point (the caller sets status and time).
  EXPECT_NEAR(info.objective, ReferenceObjective(p, v), 1e-12 * (1.0 + info.objective));
  EXPECT_NEAR(info.kkt_residual, ReferenceKkt(p, v), 1e-12);
  EXPECT_GT(info.function_evaluations, 0);
  EXPECT_EQ(info.iterations, info.function_evaluations);
  EXPECT_EQ(info.status, SpeedSolveStatus::kUnsolved);
}

TEST(NloptSpeedSolver, EvaluationLimitMapsToMaxIterations) {
  std::mt19937 rng(17);
  SpeedProblem p = MakeInstance(30, kCold, 1.0, 0.9, 3.4, rng, 0.2);
  SpeedOptimizerSettings settings;
  settings.solver = SpeedSolverKind::kNloptLbfgs;
  settings.nlopt_max_evaluations = 2;  // far too few from a start at the upper bound
  Eigen::VectorXd v = p.v_max, g(30);
  SpeedSolveInfo info;
  EXPECT_EQ(SolveSpeedProblemWithNlopt(p, settings, v, g, &info), SpeedSolveStatus::kMaxIterations);
  ExpectWithinBounds(p, v);
  EXPECT_GT(info.kkt_residual, settings.kkt_tolerance);
  EXPECT_LT(info.function_evaluations, 10);  // NLopt's limit is approximate (LBFGS may overrun by one)
}

TEST(NloptSpeedSolver, NeverBeatsTheActiveSetPath) {
  std::mt19937 rng(4242);
  for (const Case& c : Cases()) {
    // Keeps the reference solver's time small (its tight-tolerance runs take seconds at n = 1000 with
    // strong smoothing); n = 5000 is covered by the KKT test.
    if (c.n > 1000 || (c.n == 1000 && c.beta > 1.0)) continue;
    SCOPED_TRACE(::testing::Message() << "n=" << c.n << " beta=" << c.beta << " active=" << c.active);
    SpeedProblem p = MakeCase(c, rng);
    SpeedOptimizer ours(c.n);
    SpeedOptimizerSettings ref_settings;
    ref_settings.solver = SpeedSolverKind::kNloptLbfgs;
    SpeedOptimizer ref(c.n, ref_settings);
    SpeedSolution a(c.n), b(c.n);
    Eigen::VectorXd v0(c.n);
    DefaultInitialSpeeds(p, v0);
    ours.Solve(p, v0, &a);
    ref.Solve(p, v0, &b);
    ExpectWithinBounds(p, b.v);
    const double Fa = ReferenceObjective(p, a.v), Fb = ReferenceObjective(p, b.v);
    EXPECT_LE(Fa, Fb + 1e-10 * (1.0 + std::abs(Fb))) << "ours " << Fa << " nlopt " << Fb;
    // Where NLopt also converged tightly, the two answers agree.
    if (b.info.kkt_residual < 1e-7 && c.beta > 0.0) {
      EXPECT_LT((a.v - b.v).lpNorm<Eigen::Infinity>(), 1e-3);
    }
  }
}

TEST(NloptSpeedSolver, OtherAlgorithmsRunBehindTheSameInterface) {
  std::mt19937 rng(99);
  SpeedProblem p = MakeInstance(20, kHot, 0.11, 0.9, 2.6, rng);
  SpeedSolution ours(20);
  SpeedOptimizer(20).Solve(p, &ours);
  for (SpeedSolverKind kind :
       {SpeedSolverKind::kNloptTnewton, SpeedSolverKind::kNloptSlsqp, SpeedSolverKind::kNloptMma}) {
    SpeedOptimizerSettings s;
    s.solver = kind;
    SpeedOptimizer opt(20, s);
    SpeedSolution sol(20);
    opt.Solve(p, &sol);
    ExpectWithinBounds(p, sol.v);
    EXPECT_NE(sol.info.status, SpeedSolveStatus::kInvalidInput);
    EXPECT_GT(sol.info.function_evaluations, 0);
    EXPECT_LE(ours.info.objective, sol.info.objective + 1e-10);
    EXPECT_NEAR(sol.info.objective, ours.info.objective, 1e-4);
  }
}

}  // namespace
}  // namespace arcloop
