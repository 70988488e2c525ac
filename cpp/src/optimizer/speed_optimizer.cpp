// Speed-profile optimizer (see speed_optimizer.h for the problem, the method and the guarantees).
#include "arcloop/optimizer/speed_optimizer.h"

#include <nlopt.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "arcloop/util/throw.h"

namespace arcloop {

namespace {

using Clock = std::chrono::steady_clock;
using StateVector = Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1>;

double Seconds(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

bool Finite(double x) { return std::isfinite(x); }

SpeedProblemCheck Fail(const char* argument, const char* message, int index = -1, double value = 0.0) {
  SpeedProblemCheck c;
  c.argument = argument;
  c.message = message;
  c.index = index;
  c.value = value;
  return c;
}

// f(v) = exp(b) v^a.
inline double Deposit(double a, double b, double v) { return std::exp(b + a * std::log(v)); }

// (1 + x)^a - 1 without cancellation: the binomial series for small |x| (the last Newton steps, where
// it is exact to rounding and much cheaper), expm1(a log1p(x)) otherwise.
inline double PowerMinusOne(double x, double a) {
  if (x == 0.0) return 0.0;
  if (std::abs(x) < 1e-3) {
    // Terms up to x^6; the first dropped one is below |a| 1e-21 relative to a x.
    double s = 1.0 + (a - 5.0) / 6.0 * x;
    s = 1.0 + (a - 4.0) / 5.0 * x * s;
    s = 1.0 + (a - 3.0) / 4.0 * x * s;
    s = 1.0 + (a - 2.0) / 3.0 * x * s;
    s = 1.0 + (a - 1.0) / 2.0 * x * s;
    return a * x * s;
  }
  return std::expm1(a * std::log1p(x));
}

}  // namespace

const char* ToString(SpeedSolveStatus status) {
  switch (status) {
    case SpeedSolveStatus::kSolved: return "solved";
    case SpeedSolveStatus::kSolvedInaccurate: return "solved_inaccurate";
    case SpeedSolveStatus::kMaxIterations: return "max_iterations";
    case SpeedSolveStatus::kLineSearchFailed: return "line_search_failed";
    case SpeedSolveStatus::kNumericalError: return "numerical_error";
    case SpeedSolveStatus::kInvalidInput: return "invalid_input";
    case SpeedSolveStatus::kUnsolved: return "unsolved";
  }
  return "unknown";
}

// ---- problem, solution ---------------------------------------------------------------------------

SpeedProblem::SpeedProblem(int n) {
  ARCLOOP_THROW_UNLESS(n >= 1, "SpeedProblem: n must be >= 1, got ", n);
  dh_target = Eigen::VectorXd::Zero(n);
  weights = Eigen::VectorXd::Ones(n);
  v_min = Eigen::VectorXd::Constant(n, 3.0);
  v_max = Eigen::VectorXd::Constant(n, 17.0);
  v_prev = Eigen::VectorXd::Zero(n);
}

void SpeedProblem::SetBounds(double v_min_all, double v_max_all) {
  v_min.setConstant(v_min_all);
  v_max.setConstant(v_max_all);
}

SpeedSolution::SpeedSolution(int n) {
  ARCLOOP_THROW_UNLESS(n >= 1, "SpeedSolution: n must be >= 1, got ", n);
  v = Eigen::VectorXd::Zero(n);
  active = StateVector::Zero(n);
}

SpeedProblemCheck CheckSpeedProblem(const SpeedProblem& p) {
  const Eigen::Index n = p.dh_target.size();
  if (n < 1) return Fail("dh_target", "is empty");
  if (p.weights.size() != n) return Fail("weights", "has a different length than dh_target", -1, p.weights.size());
  if (p.v_min.size() != n) return Fail("v_min", "has a different length than dh_target", -1, p.v_min.size());
  if (p.v_max.size() != n) return Fail("v_max", "has a different length than dh_target", -1, p.v_max.size());
  if (!Finite(p.a)) return Fail("a", "is not finite", -1, p.a);
  if (!(p.a < 0.0)) return Fail("a", "must be negative (dh = exp(b) v^a decreases with speed)", -1, p.a);
  if (!Finite(p.b)) return Fail("b", "is not finite", -1, p.b);
  if (!Finite(p.beta)) return Fail("beta", "is not finite", -1, p.beta);
  if (p.beta < 0.0) return Fail("beta", "must be >= 0", -1, p.beta);
  if (!Finite(p.alpha)) return Fail("alpha", "is not finite", -1, p.alpha);
  if (p.alpha < 0.0) return Fail("alpha", "must be >= 0", -1, p.alpha);
  for (Eigen::Index k = 0; k < n; ++k) {
    const int i = static_cast<int>(k);
    if (!Finite(p.dh_target[k])) return Fail("dh_target", "is not finite", i, p.dh_target[k]);
    if (!Finite(p.weights[k])) return Fail("weights", "is not finite", i, p.weights[k]);
    if (p.weights[k] < 0.0) return Fail("weights", "must be >= 0", i, p.weights[k]);
    if (!Finite(p.v_min[k])) return Fail("v_min", "is not finite", i, p.v_min[k]);
    if (!Finite(p.v_max[k])) return Fail("v_max", "is not finite", i, p.v_max[k]);
    if (!(p.v_min[k] > 0.0)) return Fail("v_min", "must be a positive speed", i, p.v_min[k]);
    if (!(p.v_min[k] < p.v_max[k])) return Fail("v_min", "must be < v_max", i, p.v_min[k]);
  }
  if (p.alpha > 0.0) {
    if (p.v_prev.size() != n) return Fail("v_prev", "has a different length than dh_target (needed: alpha > 0)", -1, p.v_prev.size());
    for (Eigen::Index k = 0; k < n; ++k) {
      if (!Finite(p.v_prev[k])) return Fail("v_prev", "is not finite", static_cast<int>(k), p.v_prev[k]);
      if (!(p.v_prev[k] > 0.0)) return Fail("v_prev", "must be a positive speed", static_cast<int>(k), p.v_prev[k]);
    }
  }
  return {};
}

SpeedProblemCheck CheckInitialSpeeds(const SpeedProblem& p, const Eigen::Ref<const Eigen::VectorXd>& v0) {
  if (v0.size() != p.dh_target.size()) return Fail("v0", "has a different length than dh_target", -1, v0.size());
  for (Eigen::Index k = 0; k < v0.size(); ++k) {
    if (!Finite(v0[k])) return Fail("v0", "is not finite", static_cast<int>(k), v0[k]);
    if (!(v0[k] > 0.0)) return Fail("v0", "must be a positive speed", static_cast<int>(k), v0[k]);
  }
  return {};
}

// ---- objective ---------------------------------------------------------------------------------

double SpeedObjective(const SpeedProblem& p, const Eigen::Ref<const Eigen::VectorXd>& v) {
  const Eigen::Index n = v.size();
  double data = 0.0, smooth = 0.0, prox = 0.0;
  for (Eigen::Index k = 0; k < n; ++k) {
    const double r = p.dh_target[k] - Deposit(p.a, p.b, v[k]);
    data += p.weights[k] * r * r;
    if (k + 1 < n) {
      const double d = v[k + 1] - v[k];
      smooth += d * d;
    }
    if (p.alpha > 0.0) {
      const double e = v[k] - p.v_prev[k];
      prox += e * e;
    }
  }
  return data + p.beta * smooth + p.alpha * prox;
}

double SpeedObjectiveAndGradient(const SpeedProblem& p, const Eigen::Ref<const Eigen::VectorXd>& v,
                                 Eigen::Ref<Eigen::VectorXd> g) {
  const Eigen::Index n = v.size();
  double data = 0.0, smooth = 0.0, prox = 0.0;
  for (Eigen::Index k = 0; k < n; ++k) {
    const double f = Deposit(p.a, p.b, v[k]);
    const double r = p.dh_target[k] - f;
    data += p.weights[k] * r * r;
    double gk = -2.0 * p.weights[k] * r * (p.a * f / v[k]);
    if (k > 0) gk += 2.0 * p.beta * (v[k] - v[k - 1]);
    if (k + 1 < n) {
      const double d = v[k + 1] - v[k];
      smooth += d * d;
      gk -= 2.0 * p.beta * d;
    }
    if (p.alpha > 0.0) {
      const double e = v[k] - p.v_prev[k];
      prox += e * e;
      gk += 2.0 * p.alpha * e;
    }
    g[k] = gk;
  }
  return data + p.beta * smooth + p.alpha * prox;
}

double ProjectedGradientResidual(const SpeedProblem& p, const Eigen::Ref<const Eigen::VectorXd>& v,
                                 const Eigen::Ref<const Eigen::VectorXd>& g) {
  double worst = 0.0;
  for (Eigen::Index k = 0; k < v.size(); ++k) {
    const double moved = std::clamp(v[k] - g[k], p.v_min[k], p.v_max[k]);
    const double e = std::abs(moved - v[k]);
    if (!(e <= worst)) worst = e;  // also propagates NaN
  }
  return worst;
}

void DefaultInitialSpeeds(const SpeedProblem& p, Eigen::Ref<Eigen::VectorXd> v) {
  for (Eigen::Index k = 0; k < v.size(); ++k) {
    const double dh = p.dh_target[k];
    const double inv = dh > 0.0 ? std::exp((std::log(dh) - p.b) / p.a) : p.v_max[k];
    v[k] = std::clamp(Finite(inv) ? inv : p.v_max[k], p.v_min[k], p.v_max[k]);
  }
}

// ---- tridiagonal box QP (primal-dual active set) ----------------------------------------------------

TridiagonalBoxQp::TridiagonalBoxQp(int n) {
  ARCLOOP_THROW_UNLESS(n >= 1, "TridiagonalBoxQp: n must be >= 1, got ", n);
  for (Eigen::VectorXd* x : {&cp_, &dp_, &sl_, &su_, &zl_, &zu_, &dd_, &rhs_, &dx_}) x->setZero(n);
}

TridiagonalBoxQp::Result TridiagonalBoxQp::Solve(
    const Eigen::Ref<const Eigen::VectorXd>& diag, const Eigen::Ref<const Eigen::VectorXd>& off,
    const Eigen::Ref<const Eigen::VectorXd>& g, const Eigen::Ref<const Eigen::VectorXd>& lower,
    const Eigen::Ref<const Eigen::VectorXd>& upper, int max_iterations,
    Eigen::Ref<StateVector> state, Eigen::Ref<Eigen::VectorXd> p) {
  // A good guess (warm start) converges in a few active-set iterations. From a poor guess the
  // active set of a strongly coupled chain is corrected only at block edges, one index per
  // iteration, so after a short budget an interior-point solve (bounded iteration count, one
  // O(n) Thomas solve each) supplies the active-set guess and the active-set method finishes
  // exactly from there (crossover).
  const int first = std::min(max_iterations, kPdasFirstBudget);
  Result r = Pdas(diag, off, g, lower, upper, first, state, p);
  if (r.converged || !r.positive_pivots || first >= max_iterations) return r;
  const Eigen::Index n = diag.size();
  if (!InteriorPoint(diag, off, g, lower, upper, &r.interior_point_iterations)) return r;
  for (Eigen::Index k = 0; k < n; ++k) {
    // sl_, su_: distances to the bounds; zl_, zu_: their multipliers.
    if (sl_[k] <= su_[k] && zl_[k] > diag[k] * sl_[k]) state[k] = -1;
    else if (su_[k] < sl_[k] && zu_[k] > diag[k] * su_[k]) state[k] = +1;
    else state[k] = 0;
  }
  Result r2 = Pdas(diag, off, g, lower, upper, max_iterations - first, state, p);
  r2.iterations += r.iterations;
  r2.bound_changes += r.bound_changes;
  r2.interior_point_iterations = r.interior_point_iterations;
  return r2;
}

bool TridiagonalBoxQp::InteriorPoint(const Eigen::Ref<const Eigen::VectorXd>& diag,
                                     const Eigen::Ref<const Eigen::VectorXd>& off,
                                     const Eigen::Ref<const Eigen::VectorXd>& g,
                                     const Eigen::Ref<const Eigen::VectorXd>& lower,
                                     const Eigen::Ref<const Eigen::VectorXd>& upper, int* iterations) {
  // Primal-dual path following on  H x + g - zl + zu = 0,  (x - l) zl = mu,  (u - x) zu = mu.
  const Eigen::Index n = diag.size();
  double gscale = 1.0;
  for (Eigen::Index k = 0; k < n; ++k) gscale = std::max(gscale, std::abs(g[k]));
  Eigen::VectorXd& x = dx_;  // the primal iterate (dp_ holds Thomas' work, rhs_ the step)
  for (Eigen::Index k = 0; k < n; ++k) {
    const double width = upper[k] - lower[k];
    x[k] = std::clamp(0.0, lower[k] + 0.1 * width, upper[k] - 0.1 * width);
    sl_[k] = x[k] - lower[k];
    su_[k] = upper[k] - x[k];
    const double z0 = std::max(1e-3 * gscale, std::abs(g[k]));
    zl_[k] = z0;
    zu_[k] = z0;
  }
  auto hx = [&](Eigen::Index k, const Eigen::VectorXd& y) {
    double v = diag[k] * y[k];
    if (k > 0) v += off[k - 1] * y[k - 1];
    if (k + 1 < n) v += off[k] * y[k + 1];
    return v;
  };
  for (int it = 0; it < kInteriorPointMaxIterations; ++it) {
    *iterations = it + 1;
    double mu = 0.0, rinf = 0.0;
    for (Eigen::Index k = 0; k < n; ++k) {
      mu += sl_[k] * zl_[k] + su_[k] * zu_[k];
      rinf = std::max(rinf, std::abs(hx(k, x) + g[k] - zl_[k] + zu_[k]));
    }
    mu /= static_cast<double>(2 * n);
    if (!std::isfinite(mu) || !std::isfinite(rinf)) return false;
    if (rinf <= 1e-11 * gscale && mu <= 1e-13 * gscale) break;
    const double sigma = 0.1;
    // Reduced Newton system (H + Zl/Sl + Zu/Su) dx = -(H x + g) + sigma mu (1/sl - 1/su).
    for (Eigen::Index k = 0; k < n; ++k) {
      dd_[k] = diag[k] + zl_[k] / sl_[k] + zu_[k] / su_[k];
      rhs_[k] = -(hx(k, x) + g[k]) + sigma * mu * (1.0 / sl_[k] - 1.0 / su_[k]);
    }
    for (Eigen::Index k = 0; k < n; ++k) {
      const double sub = k > 0 ? off[k - 1] : 0.0;
      const double denom = dd_[k] - (k > 0 ? sub * cp_[k - 1] : 0.0);
      if (!(denom > 0.0)) return false;
      cp_[k] = (k + 1 < n ? off[k] : 0.0) / denom;
      dp_[k] = (rhs_[k] - (k > 0 ? sub * dp_[k - 1] : 0.0)) / denom;
    }
    rhs_[n - 1] = dp_[n - 1];
    for (Eigen::Index k = n - 2; k >= 0; --k) rhs_[k] = dp_[k] - cp_[k] * rhs_[k + 1];
    // Step lengths to the boundary (fraction 0.995), primal and dual separately.
    double ap = 1.0, ad = 1.0;
    for (Eigen::Index k = 0; k < n; ++k) {
      const double d = rhs_[k];
      if (d < 0.0) ap = std::min(ap, 0.995 * sl_[k] / -d);
      if (d > 0.0) ap = std::min(ap, 0.995 * su_[k] / d);
      const double dzl = (sigma * mu - sl_[k] * zl_[k] - zl_[k] * d) / sl_[k];
      const double dzu = (sigma * mu - su_[k] * zu_[k] + zu_[k] * d) / su_[k];
      if (dzl < 0.0) ad = std::min(ad, 0.995 * zl_[k] / -dzl);
      if (dzu < 0.0) ad = std::min(ad, 0.995 * zu_[k] / -dzu);
    }
    for (Eigen::Index k = 0; k < n; ++k) {
      const double d = rhs_[k];
      const double dzl = (sigma * mu - sl_[k] * zl_[k] - zl_[k] * d) / sl_[k];
      const double dzu = (sigma * mu - su_[k] * zu_[k] + zu_[k] * d) / su_[k];
      x[k] += ap * d;
      sl_[k] = std::max(x[k] - lower[k], 1e-300);
      su_[k] = std::max(upper[k] - x[k], 1e-300);
      zl_[k] += ad * dzl;
      zu_[k] += ad * dzu;
    }
  }
  return true;
}

TridiagonalBoxQp::Result TridiagonalBoxQp::Pdas(
    const Eigen::Ref<const Eigen::VectorXd>& diag, const Eigen::Ref<const Eigen::VectorXd>& off,
    const Eigen::Ref<const Eigen::VectorXd>& g, const Eigen::Ref<const Eigen::VectorXd>& lower,
    const Eigen::Ref<const Eigen::VectorXd>& upper, int max_iterations,
    Eigen::Ref<StateVector> state, Eigen::Ref<Eigen::VectorXd> p) {
  Result result;
  const Eigen::Index n = diag.size();
  if (n == 0 || n > cp_.size()) {
    result.positive_pivots = false;
    return result;
  }
  auto off_at = [&](Eigen::Index k) { return off[k]; };  // coupling of k and k+1
  for (int it = 0; it < max_iterations; ++it) {
    ++result.iterations;
    // Forward sweep of Thomas' algorithm on the system whose fixed rows are p_k = bound.
    for (Eigen::Index k = 0; k < n; ++k) {
      if (state[k] != 0) {
        cp_[k] = 0.0;
        dp_[k] = state[k] < 0 ? lower[k] : upper[k];
        continue;
      }
      double rhs = -g[k];
      double sub = 0.0;
      if (k > 0) {
        if (state[k - 1] == 0) sub = off_at(k - 1);
        else rhs -= off_at(k - 1) * dp_[k - 1];  // dp_ of a fixed row is its value
      }
      double sup = 0.0;
      if (k + 1 < n) {
        if (state[k + 1] == 0) sup = off_at(k);
        else rhs -= off_at(k) * (state[k + 1] < 0 ? lower[k + 1] : upper[k + 1]);
      }
      const double denom = diag[k] - (sub != 0.0 ? sub * cp_[k - 1] : 0.0);
      if (!(denom > 1e-13 * std::abs(diag[k])) || !(denom > 0.0)) {
        result.positive_pivots = false;
        return result;
      }
      const double inv = 1.0 / denom;  // one division on the sweep's serial dependency chain
      cp_[k] = sup * inv;
      dp_[k] = (rhs - (sub != 0.0 ? sub * dp_[k - 1] : 0.0)) * inv;
    }
    p[n - 1] = dp_[n - 1];
    for (Eigen::Index k = n - 2; k >= 0; --k) p[k] = dp_[k] - cp_[k] * p[k + 1];

    // Active-set update: y = p - z / diag with z = H p + g the bound multiplier (zero on free rows).
    int changes = 0;
    for (Eigen::Index k = 0; k < n; ++k) {
      std::int8_t next = state[k];
      if (state[k] == 0) {
        if (p[k] < lower[k]) next = -1;
        else if (p[k] > upper[k]) next = +1;
      } else {
        double z = g[k] + diag[k] * p[k];
        if (k > 0) z += off_at(k - 1) * p[k - 1];
        if (k + 1 < n) z += off_at(k) * p[k + 1];
        if (state[k] < 0 && z < 0.0) {
          next = (diag[k] > 0.0 && p[k] - z / diag[k] > upper[k]) ? +1 : 0;
        } else if (state[k] > 0 && z > 0.0) {
          next = (diag[k] > 0.0 && p[k] - z / diag[k] < lower[k]) ? -1 : 0;
        }
      }
      if (next != state[k]) {
        state[k] = next;
        ++changes;
      }
    }
    result.bound_changes += changes;
    if (changes == 0) {
      result.converged = true;
      for (Eigen::Index k = 0; k < n; ++k) p[k] = std::clamp(p[k], lower[k], upper[k]);
      return result;
    }
  }
  for (Eigen::Index k = 0; k < n; ++k) p[k] = std::clamp(p[k], lower[k], upper[k]);
  return result;
}

// ---- the optimizer ---------------------------------------------------------------------------------

struct SpeedOptimizer::Workspace {
  explicit Workspace(int n_, const SpeedOptimizerSettings& s)
      : n(n_), settings(s), qp(n_) {
    for (Eigen::VectorXd* x : {&v, &g, &f, &r, &c_exact, &c_gn, &diag, &lower, &upper, &p, &vt, &df, &s_step,
                               &v_init})
      x->setZero(n);
    off.setZero(std::max(1, n - 1));
    state.setZero(n);
    state_try.setZero(n);
    prev_state.setZero(n);
  }

  int n;
  SpeedOptimizerSettings settings;
  TridiagonalBoxQp qp;
  Eigen::VectorXd v, g, f, r, c_exact, c_gn, diag, off, lower, upper, p, vt, df, s_step, v_init;
  StateVector state, state_try, prev_state;
  bool has_prev_state{false};
  int evaluations{0};
  const SpeedProblem* problem{nullptr};  // during an NLopt solve
};

SpeedOptimizer::SpeedOptimizer(int n, const SpeedOptimizerSettings& settings) {
  ARCLOOP_THROW_UNLESS(n >= 1, "SpeedOptimizer: n must be >= 1, got ", n);
  ARCLOOP_THROW_UNLESS(settings.kkt_tolerance > 0.0, "SpeedOptimizer: kkt_tolerance must be > 0, got ",
                       settings.kkt_tolerance);
  ARCLOOP_THROW_UNLESS(settings.max_iterations >= 1 && settings.max_qp_iterations >= 1,
                       "SpeedOptimizer: iteration limits must be >= 1");
  ws_ = std::make_unique<Workspace>(n, settings);
}
SpeedOptimizer::SpeedOptimizer(SpeedOptimizer&&) noexcept = default;
SpeedOptimizer& SpeedOptimizer::operator=(SpeedOptimizer&&) noexcept = default;
SpeedOptimizer::~SpeedOptimizer() = default;

int SpeedOptimizer::size() const { return ws_->n; }
const SpeedOptimizerSettings& SpeedOptimizer::settings() const { return ws_->settings; }
SpeedOptimizerSettings& SpeedOptimizer::mutable_settings() { return ws_->settings; }
void SpeedOptimizer::ResetWarmStart() { ws_->has_prev_state = false; }

SpeedSolveStatus SpeedOptimizer::Solve(const SpeedProblem& problem, SpeedSolution* solution) {
  Workspace& w = *ws_;
  if (problem.size() != w.n || !CheckSpeedProblem(problem).ok()) {
    if (solution) solution->info = SpeedSolveInfo{};
    if (solution) solution->info.status = SpeedSolveStatus::kInvalidInput;
    return SpeedSolveStatus::kInvalidInput;
  }
  DefaultInitialSpeeds(problem, w.v_init);
  return Solve(problem, w.v_init, solution);
}

namespace {

double NloptObjective(unsigned n, const double* x, double* grad, void* data);

nlopt_algorithm NloptAlgorithmOf(SpeedSolverKind kind) {
  switch (kind) {
    case SpeedSolverKind::kNloptTnewton: return NLOPT_LD_TNEWTON_PRECOND_RESTART;
    case SpeedSolverKind::kNloptSlsqp: return NLOPT_LD_SLSQP;
    case SpeedSolverKind::kNloptMma: return NLOPT_LD_MMA;
    default: return NLOPT_LD_LBFGS;
  }
}

}  // namespace

struct NloptContext {
  const SpeedProblem* problem;
  Eigen::VectorXd* g;
  int* evaluations;
};

namespace {
double NloptObjective(unsigned n, const double* x, double* grad, void* data) {
  auto* ctx = static_cast<NloptContext*>(data);
  ++*ctx->evaluations;
  Eigen::Map<const Eigen::VectorXd> xv(x, n);
  if (grad) {
    Eigen::Map<Eigen::VectorXd> gv(grad, n);
    return SpeedObjectiveAndGradient(*ctx->problem, xv, gv);
  }
  return SpeedObjective(*ctx->problem, xv);
}
}  // namespace

SpeedSolveStatus SpeedOptimizer::Solve(const SpeedProblem& problem, const Eigen::Ref<const Eigen::VectorXd>& v0,
                                       SpeedSolution* solution) {
  const Clock::time_point t0 = Clock::now();
  Workspace& w = *ws_;
  const SpeedOptimizerSettings& set = w.settings;
  if (solution == nullptr) return SpeedSolveStatus::kInvalidInput;
  SpeedSolveInfo& info = solution->info;
  info = SpeedSolveInfo{};
  const Eigen::Index n = w.n;
  auto finish = [&](SpeedSolveStatus status) {
    info.status = status;
    info.solve_time = Seconds(t0);
    return status;
  };
  if (problem.size() != n || solution->v.size() != n || solution->active.size() != n)
    return finish(SpeedSolveStatus::kInvalidInput);
  const SpeedProblemCheck check = CheckSpeedProblem(problem);
  if (!check.ok()) return finish(SpeedSolveStatus::kInvalidInput);
  if (!CheckInitialSpeeds(problem, v0).ok()) {
    DefaultInitialSpeeds(problem, solution->v);
    solution->active.setZero();
    return finish(SpeedSolveStatus::kInvalidInput);
  }
  const Eigen::VectorXd& lo = problem.v_min;
  const Eigen::VectorXd& hi = problem.v_max;
  for (Eigen::Index k = 0; k < n; ++k) w.v[k] = std::clamp(v0[k], lo[k], hi[k]);

  auto write_solution = [&]() {
    for (Eigen::Index k = 0; k < n; ++k) {
      const double vk = std::clamp(w.v[k], lo[k], hi[k]);
      solution->v[k] = vk;
      solution->active[k] = vk <= lo[k] ? -1 : (vk >= hi[k] ? +1 : 0);
    }
    w.prev_state = solution->active;
    w.has_prev_state = true;
  };

  // ---- the NLopt reference solvers --------------------------------------------------------------
  if (set.solver != SpeedSolverKind::kActiveSet) {
    int evaluations = 0;
    NloptContext ctx{&problem, &w.g, &evaluations};
    nlopt_opt opt = nlopt_create(NloptAlgorithmOf(set.solver), static_cast<unsigned>(n));
    if (opt == nullptr) {
      write_solution();
      return finish(SpeedSolveStatus::kNumericalError);
    }
    nlopt_set_lower_bounds(opt, lo.data());
    nlopt_set_upper_bounds(opt, hi.data());
    nlopt_set_min_objective(opt, &NloptObjective, &ctx);
    nlopt_set_ftol_rel(opt, set.nlopt_ftol_rel);
    nlopt_set_xtol_rel(opt, set.nlopt_xtol_rel);
    nlopt_set_maxeval(opt, set.nlopt_max_evaluations);
    double fmin = 0.0;
    const nlopt_result res = nlopt_optimize(opt, w.v.data(), &fmin);
    nlopt_destroy(opt);
    for (Eigen::Index k = 0; k < n; ++k) {
      if (!Finite(w.v[k])) w.v[k] = std::clamp(v0[k], lo[k], hi[k]);
      w.v[k] = std::clamp(w.v[k], lo[k], hi[k]);
    }
    write_solution();
    info.objective = SpeedObjectiveAndGradient(problem, solution->v, w.g);
    info.kkt_residual = ProjectedGradientResidual(problem, solution->v, w.g);
    info.iterations = evaluations;
    info.function_evaluations = evaluations;
    SpeedSolveStatus status;
    if (info.kkt_residual <= set.kkt_tolerance) status = SpeedSolveStatus::kSolved;
    else if (res == NLOPT_MAXEVAL_REACHED || res == NLOPT_MAXTIME_REACHED) status = SpeedSolveStatus::kMaxIterations;
    else if (res > 0 || res == NLOPT_ROUNDOFF_LIMITED)
      status = info.kkt_residual <= set.kkt_tolerance_inaccurate ? SpeedSolveStatus::kSolvedInaccurate
                                                                 : SpeedSolveStatus::kLineSearchFailed;
    else status = SpeedSolveStatus::kNumericalError;
    return finish(status);
  }

  // ---- Newton / Gauss-Newton SQP with the tridiagonal active-set QP ----------------------------------
  // Per iteration: one fused pass (step update, gradient, KKT residual, curvatures, QP bounds), the QP
  // (a few O(n) sweeps), and one fused pass per line-search trial (trial point, objective decrease).
  const SpeedProblem& pr = problem;
  const double a = pr.a, tb = 2.0 * pr.beta, ta = 2.0 * pr.alpha;
  const bool prox = pr.alpha > 0.0;
  for (Eigen::Index k = 0; k < n; ++k) {
    w.f[k] = Deposit(pr.a, pr.b, w.v[k]);
    w.r[k] = pr.dh_target[k] - w.f[k];
  }
  info.function_evaluations = 1;
  double diag_scale = 0.0;
  // Gradient, KKT residual, curvatures and QP bounds at w.v; with `step`, first moves v to vt
  // (f += df). Returns the KKT residual.
  auto prepare = [&](bool step) {
    if (step) {
      for (Eigen::Index k = 0; k < n; ++k) {
        w.v[k] = w.vt[k];
        w.f[k] += w.df[k];
        w.r[k] = pr.dh_target[k] - w.f[k];
      }
    }
    double kkt = 0.0;
    diag_scale = 0.0;
    for (Eigen::Index k = 0; k < n; ++k) {
      const double vk = w.v[k], fk = w.f[k], rk = w.r[k], wk = pr.weights[k];
      const double iv = 1.0 / vk;
      const double fp = a * fk * iv;
      double gk = -2.0 * wk * rk * fp;
      double conv = ta;
      if (k > 0) {
        gk += tb * (vk - w.v[k - 1]);
        conv += tb;
      }
      if (k + 1 < n) {
        gk -= tb * (w.v[k + 1] - vk);
        conv += tb;
      }
      if (prox) gk += ta * (vk - pr.v_prev[k]);
      w.g[k] = gk;
      const double moved = std::clamp(vk - gk, lo[k], hi[k]) - vk;
      const double e = std::abs(moved);
      if (!(e <= kkt)) kkt = e;
      const double cgn = wk * fp * fp;
      w.c_gn[k] = cgn;
      w.c_exact[k] = cgn - wk * rk * (a * (a - 1.0) * fk * iv * iv);
      w.diag[k] = conv;  // the convex part; curvature added per mode
      diag_scale = std::max(diag_scale, conv + 2.0 * cgn);
      w.lower[k] = lo[k] - vk;
      w.upper[k] = hi[k] - vk;
    }
    return kkt;
  };
  double kkt = prepare(false);
  const double kkt_start = kkt;
  double F = 0.0;
  {
    double data = 0.0, smooth = 0.0, px = 0.0;
    for (Eigen::Index k = 0; k < n; ++k) {
      data += pr.weights[k] * w.r[k] * w.r[k];
      if (k + 1 < n) smooth += (w.v[k + 1] - w.v[k]) * (w.v[k + 1] - w.v[k]);
      if (prox) px += (w.v[k] - pr.v_prev[k]) * (w.v[k] - pr.v_prev[k]);
    }
    F = data + pr.beta * smooth + pr.alpha * px;
  }
  if (!Finite(F)) {
    write_solution();
    return finish(SpeedSolveStatus::kNumericalError);
  }
  const bool warm = set.warm_start_active_set && w.has_prev_state;
  for (Eigen::Index k = 0; k < n; ++k) {
    if (warm) {
      w.state[k] = w.prev_state[k];
    } else {
      w.state[k] = (w.v[k] <= lo[k] && w.g[k] > 0.0) ? -1 : ((w.v[k] >= hi[k] && w.g[k] < 0.0) ? +1 : 0);
    }
  }
  w.off.setConstant(-tb);
  SpeedSolveStatus status = SpeedSolveStatus::kMaxIterations;
  for (int iter = 0;; ++iter) {
    if (!Finite(kkt)) {
      status = SpeedSolveStatus::kNumericalError;
      break;
    }
    if (kkt <= set.kkt_tolerance) {
      status = SpeedSolveStatus::kSolved;
      break;
    }
    if (iter >= set.max_iterations) {
      status = SpeedSolveStatus::kMaxIterations;
      break;
    }
    info.iterations = iter + 1;
    const double reg = 1e-13 * (diag_scale > 0.0 ? diag_scale : 1.0);

    // The exact Hessian first (quadratic convergence), then the convexified one (r f'' dropped where it
    // lowers the curvature: an M-matrix, so the active-set QP converges).
    bool have_step = false;
    // Far from the solution the convexified (Gauss-Newton) model takes the better steps; near it the
    // exact Hessian converges quadratically.
    const bool exact = set.second_order_term && !(kkt > set.exact_hessian_below * kkt_start);
    for (int mode = exact ? 0 : 1; mode < 2 && !have_step; ++mode) {
      if (mode == 0) {
        for (Eigen::Index k = 0; k < n; ++k) w.diag[k] += 2.0 * w.c_exact[k] + reg;
      } else {
        for (Eigen::Index k = 0; k < n; ++k) {
          const double conv = exact ? w.diag[k] - 2.0 * w.c_exact[k] - reg : w.diag[k];
          w.diag[k] = conv + 2.0 * std::max(w.c_exact[k], w.c_gn[k]) + reg;
        }
        if (exact) ++info.hessian_fallbacks;
      }
      w.state_try = w.state;
      const TridiagonalBoxQp::Result qr =
          w.qp.Solve(w.diag, w.off, w.g, w.lower, w.upper, set.max_qp_iterations, w.state_try, w.p);
      info.qp_iterations += qr.iterations;
      info.bound_changes += qr.bound_changes;
      info.interior_point_iterations += qr.interior_point_iterations;
      if (qr.converged && w.g.dot(w.p) < 0.0) {
        have_step = true;
        w.state = w.state_try;
      }
    }
    if (!have_step) {
      // Last resort: a diagonally scaled projected-gradient step (a descent direction unless KKT).
      for (Eigen::Index k = 0; k < n; ++k) {
        w.p[k] = std::clamp(-w.g[k] / w.diag[k], w.lower[k], w.upper[k]);
        w.state[k] = w.p[k] <= w.lower[k] ? -1 : (w.p[k] >= w.upper[k] ? +1 : 0);
      }
    }
    const double gtp = w.g.dot(w.p);
    if (!(gtp < 0.0)) {
      status = kkt <= set.kkt_tolerance_inaccurate ? SpeedSolveStatus::kSolvedInaccurate
                                                   : SpeedSolveStatus::kLineSearchFailed;
      break;
    }
    // Armijo backtracking on the true objective; F(vt) - F(v) is summed term by term without
    // cancellation (df = f expm1(a log1p(s/v))), so the test stays meaningful at 1e-12 KKT.
    bool accepted = false;
    double t = 1.0;
    for (int ls = 0; ls < set.max_line_search_steps; ++ls, t *= 0.5) {
      bool moved = false;
      double data = 0.0, smooth = 0.0, px = 0.0, gts = 0.0, s_prev = 0.0;
      for (Eigen::Index k = 0; k < n; ++k) {
        double vt;
        if (t == 1.0 && w.state[k] < 0) vt = lo[k];
        else if (t == 1.0 && w.state[k] > 0) vt = hi[k];
        else vt = std::clamp(w.v[k] + t * w.p[k], lo[k], hi[k]);
        w.vt[k] = vt;
        const double sk = vt - w.v[k];
        moved = moved || sk != 0.0;
        gts += w.g[k] * sk;
        const double d = w.f[k] * PowerMinusOne(sk / w.v[k], a);
        w.df[k] = d;
        data += pr.weights[k] * d * (d - 2.0 * w.r[k]);
        if (k > 0) {
          const double ds = sk - s_prev;
          smooth += ds * (2.0 * (w.v[k] - w.v[k - 1]) + ds);
        }
        if (prox) px += sk * (2.0 * (w.v[k] - pr.v_prev[k]) + sk);
        s_prev = sk;
      }
      if (!moved) break;
      const double delta = data + pr.beta * smooth + pr.alpha * px;
      ++info.function_evaluations;
      if (Finite(delta) && delta <= set.armijo_c1 * gts && gts < 0.0) {
        accepted = true;
        F += delta;
        break;
      }
    }
    if (!accepted) {
      status = kkt <= set.kkt_tolerance_inaccurate ? SpeedSolveStatus::kSolvedInaccurate
                                                   : SpeedSolveStatus::kLineSearchFailed;
      break;
    }
    kkt = prepare(true);
  }
  write_solution();
  // Report the objective and KKT residual of the returned point from scratch (true gradient).
  info.objective = SpeedObjectiveAndGradient(pr, solution->v, w.g);
  info.kkt_residual = ProjectedGradientResidual(pr, solution->v, w.g);
  if (status == SpeedSolveStatus::kSolved && !(info.kkt_residual <= set.kkt_tolerance))
    status = info.kkt_residual <= set.kkt_tolerance_inaccurate ? SpeedSolveStatus::kSolvedInaccurate
                                                               : SpeedSolveStatus::kLineSearchFailed;
  (void)F;
  return finish(status);
}

}  // namespace arcloop
