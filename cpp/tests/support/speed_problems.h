#pragma once
// Test support for the optimizer tests: speed-profile instances (bent-tube-like targets, seeded), and
// the objective, gradient and KKT residual written independently of the library from the definition in
// speed_optimizer.h. Not for production code.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "arcloop/optimizer/speed_optimizer.h"

namespace arcloop::testing {

/// A process model ln dh = a ln v + b.
struct Model {
  double a, b;
};
inline constexpr Model kHot{-0.37, 1.215};
inline constexpr Model kCold{-0.4619, 1.647};

/// F and its gradient straight from the definition.
inline double ReferenceObjective(const SpeedProblem& p, const Eigen::VectorXd& v, Eigen::VectorXd* grad = nullptr) {
  const int n = p.size();
  double F = 0.0;
  if (grad) grad->setZero(n);
  for (int k = 0; k < n; ++k) {
    const double f = std::exp(p.b) * std::pow(v[k], p.a);
    const double r = p.dh_target[k] - f;
    F += p.weights[k] * r * r;
    if (grad) (*grad)[k] += -2.0 * p.weights[k] * r * p.a * f / v[k];
    if (p.alpha > 0.0) {
      F += p.alpha * (v[k] - p.v_prev[k]) * (v[k] - p.v_prev[k]);
      if (grad) (*grad)[k] += 2.0 * p.alpha * (v[k] - p.v_prev[k]);
    }
  }
  for (int k = 0; k + 1 < n; ++k) {
    const double d = v[k + 1] - v[k];
    F += p.beta * d * d;
    if (grad) {
      (*grad)[k] -= 2.0 * p.beta * d;
      (*grad)[k + 1] += 2.0 * p.beta * d;
    }
  }
  return F;
}

/// KKT residual from the definition: interior -> |g|, at lower -> max(0, -g), at upper -> max(0, g),
/// each capped by the distance the projected step could move (same measure as the solver's).
inline double ReferenceKkt(const SpeedProblem& p, const Eigen::VectorXd& v) {
  Eigen::VectorXd g;
  ReferenceObjective(p, v, &g);
  double worst = 0.0;
  for (int k = 0; k < p.size(); ++k) {
    double x = v[k] - g[k];
    x = std::min(std::max(x, p.v_min[k]), p.v_max[k]);
    worst = std::max(worst, std::abs(x - v[k]));
  }
  return worst;
}

/// Bent-tube-like targets: a smooth once-around variation between lo_dh and hi_dh plus noise.
inline SpeedProblem MakeInstance(int n, Model m, double beta, double lo_dh, double hi_dh, std::mt19937& rng,
                                 double noise = 0.05) {
  SpeedProblem p(n);
  p.a = m.a;
  p.b = m.b;
  p.beta = beta;
  std::uniform_real_distribution<double> phase(0.0, 6.283185307179586);
  std::normal_distribution<double> gauss(0.0, noise);
  const double ph = phase(rng);
  for (int k = 0; k < n; ++k) {
    const double s = 0.5 + 0.5 * std::sin(6.283185307179586 * k / n + ph);
    p.dh_target[k] = lo_dh + (hi_dh - lo_dh) * s + gauss(rng);
  }
  p.SetBounds(3.0, 17.0);
  return p;
}

/// One instance of the sweep below.
struct Case {
  int n;
  double beta;
  bool active;  // targets beyond what the bounds can deposit
  Model model;
};

/// Sizes 2..5000 x smoothing 0..1e3 x free/active, alternating the two models.
inline std::vector<Case> Cases() {
  std::vector<Case> cases;
  const int ns[] = {2, 3, 7, 48, 50, 333, 1000, 5000};
  const double betas[] = {0.0, 0.11, 1.0, 30.0, 1e3};
  int i = 0;
  for (int n : ns)
    for (double beta : betas)
      for (bool active : {false, true}) cases.push_back({n, beta, active, (i++ % 2) ? kHot : kCold});
  return cases;
}

inline SpeedProblem MakeCase(const Case& c, std::mt19937& rng) {
  // The cold model deposits 1.40..3.12 mm over 3..17 mm/s, the hot one 1.18..2.25 mm.
  const bool cold = c.model.a == kCold.a;
  const double lo = c.active ? 0.6 : (cold ? 1.5 : 1.3);
  const double hi = c.active ? 3.6 : (cold ? 2.9 : 2.1);
  return MakeInstance(c.n, c.model, c.beta, lo, hi, rng, c.active ? 0.3 : 0.03);
}

inline void ExpectWithinBounds(const SpeedProblem& p, const Eigen::VectorXd& v) {
  for (int k = 0; k < p.size(); ++k) {
    ASSERT_TRUE(std::isfinite(v[k]));
    ASSERT_GE(v[k], p.v_min[k]) << "k=" << k;
    ASSERT_LE(v[k], p.v_max[k]) << "k=" << k;
  }
}

}  // namespace arcloop::testing
