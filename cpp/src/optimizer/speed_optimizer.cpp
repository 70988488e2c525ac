// Speed-profile optimizer (see speed_optimizer.h for the problem, the method and the guarantees): the
// problem checks, the objective, and the active-set path; the NLopt path is nlopt_speed_solver.cpp.
#include "arcloop/optimizer/speed_optimizer.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "arcloop/optimizer/nlopt_speed_solver.h"
#include "arcloop/optimizer/tridiagonal_box_qp.h"
#include "arcloop/util/throw.h"

namespace arcloop {

namespace {

using Clock = std::chrono::steady_clock;
using StateVector = TridiagonalBoxQp::ActiveSet;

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

// ---- the optimizer ---------------------------------------------------------------------------------

// Settings and every vector of the solve, sized once. The active-set path is a loop over four steps,
// each one fused O(n) pass (or the QP's few sweeps) over the segments; none allocates.
struct SpeedOptimizer::Workspace {
  Workspace(int n_, const SpeedOptimizerSettings& s) : n(n_), settings(s), qp(n_) {
    for (Eigen::VectorXd* x : {&v, &g, &f, &r, &c_exact, &c_gn, &diag, &lower, &upper, &p, &vt, &df, &v_init})
      x->setZero(n);
    off.setZero(std::max(1, n - 1));
    state.setZero(n);
    state_try.setZero(n);
    prev_state.setZero(n);
  }

  // The Newton / Gauss-Newton SQP from v (within the bounds) to the answer in v. Fills *info except
  // status and solve_time; returns the status.
  SpeedSolveStatus SolveActiveSet(const SpeedProblem& pr, SpeedSolveInfo* info);
  // Gradient g, KKT residual, curvatures c_exact and c_gn, the convex part of the QP diagonal and the
  // QP bounds at v; with `step`, first moves v to vt (f += df). Returns the KKT residual.
  double Prepare(const SpeedProblem& pr, bool step);
  // F(v) from the residuals r (after Prepare).
  double ObjectiveFromResiduals(const SpeedProblem& pr) const;
  // The step p and its active set `state`: the QP with the exact Hessian (when `exact`), else or when
  // that gives no descent the convexified one, else a diagonally scaled projected-gradient step.
  void ComputeStep(bool exact, SpeedSolveInfo* info);
  // Armijo backtracking along p on the true objective. True when the trial point vt (with
  // df = f(vt) - f(v)) gives sufficient decrease.
  bool LineSearch(const SpeedProblem& pr, SpeedSolveInfo* info);
  // v (clamped) and the bounds it sits on into *solution; keeps that active set for the next warm start.
  void WriteSolution(const SpeedProblem& pr, SpeedSolution* solution);

  int n;
  SpeedOptimizerSettings settings;
  TridiagonalBoxQp qp;
  Eigen::VectorXd v, g, f, r, c_exact, c_gn, diag, off, lower, upper, p, vt, df, v_init;
  StateVector state, state_try, prev_state;
  bool has_prev_state{false};
  double diag_scale{0.0};  // largest convexified Hessian diagonal at v (scales the regularisation)
};

double SpeedOptimizer::Workspace::Prepare(const SpeedProblem& pr, bool step) {
  const double a = pr.a, tb = 2.0 * pr.beta, ta = 2.0 * pr.alpha;
  const bool prox = pr.alpha > 0.0;
  const Eigen::VectorXd& lo = pr.v_min;
  const Eigen::VectorXd& hi = pr.v_max;
  if (step) {
    for (Eigen::Index k = 0; k < n; ++k) {
      v[k] = vt[k];
      f[k] += df[k];
      r[k] = pr.dh_target[k] - f[k];
    }
  }
  double kkt = 0.0;
  diag_scale = 0.0;
  for (Eigen::Index k = 0; k < n; ++k) {
    const double vk = v[k], fk = f[k], rk = r[k], wk = pr.weights[k];
    const double iv = 1.0 / vk;
    const double fp = a * fk * iv;
    double gk = -2.0 * wk * rk * fp;
    double conv = ta;
    if (k > 0) {
      gk += tb * (vk - v[k - 1]);
      conv += tb;
    }
    if (k + 1 < n) {
      gk -= tb * (v[k + 1] - vk);
      conv += tb;
    }
    if (prox) gk += ta * (vk - pr.v_prev[k]);
    g[k] = gk;
    const double moved = std::clamp(vk - gk, lo[k], hi[k]) - vk;
    const double e = std::abs(moved);
    if (!(e <= kkt)) kkt = e;
    const double cgn = wk * fp * fp;
    c_gn[k] = cgn;
    c_exact[k] = cgn - wk * rk * (a * (a - 1.0) * fk * iv * iv);
    diag[k] = conv;  // the convex part; curvature added per mode
    diag_scale = std::max(diag_scale, conv + 2.0 * cgn);
    lower[k] = lo[k] - vk;
    upper[k] = hi[k] - vk;
  }
  return kkt;
}

double SpeedOptimizer::Workspace::ObjectiveFromResiduals(const SpeedProblem& pr) const {
  const bool prox = pr.alpha > 0.0;
  double data = 0.0, smooth = 0.0, px = 0.0;
  for (Eigen::Index k = 0; k < n; ++k) {
    data += pr.weights[k] * r[k] * r[k];
    if (k + 1 < n) smooth += (v[k + 1] - v[k]) * (v[k + 1] - v[k]);
    if (prox) px += (v[k] - pr.v_prev[k]) * (v[k] - pr.v_prev[k]);
  }
  return data + pr.beta * smooth + pr.alpha * px;
}

void SpeedOptimizer::Workspace::ComputeStep(bool exact, SpeedSolveInfo* info) {
  const double reg = 1e-13 * (diag_scale > 0.0 ? diag_scale : 1.0);
  // The exact Hessian first (quadratic convergence), then the convexified one (r f'' dropped where it
  // lowers the curvature: an M-matrix, so the active-set QP converges).
  bool have_step = false;
  for (int mode = exact ? 0 : 1; mode < 2 && !have_step; ++mode) {
    if (mode == 0) {
      for (Eigen::Index k = 0; k < n; ++k) diag[k] += 2.0 * c_exact[k] + reg;
    } else {
      for (Eigen::Index k = 0; k < n; ++k) {
        const double conv = exact ? diag[k] - 2.0 * c_exact[k] - reg : diag[k];
        diag[k] = conv + 2.0 * std::max(c_exact[k], c_gn[k]) + reg;
      }
      if (exact) ++info->hessian_fallbacks;
    }
    state_try = state;
    const TridiagonalBoxQp::Result qr =
        qp.Solve(diag, off, g, lower, upper, settings.max_qp_iterations, state_try, p);
    info->qp_iterations += qr.iterations;
    info->bound_changes += qr.bound_changes;
    info->interior_point_iterations += qr.interior_point_iterations;
    if (qr.converged && g.dot(p) < 0.0) {
      have_step = true;
      state = state_try;
    }
  }
  if (!have_step) {
    // Last resort: a diagonally scaled projected-gradient step (a descent direction unless KKT).
    for (Eigen::Index k = 0; k < n; ++k) {
      p[k] = std::clamp(-g[k] / diag[k], lower[k], upper[k]);
      state[k] = p[k] <= lower[k] ? -1 : (p[k] >= upper[k] ? +1 : 0);
    }
  }
}

bool SpeedOptimizer::Workspace::LineSearch(const SpeedProblem& pr, SpeedSolveInfo* info) {
  // F(vt) - F(v) is summed term by term without cancellation (df = f expm1(a log1p(s/v))), so the
  // test stays meaningful at 1e-12 KKT.
  const double a = pr.a;
  const bool prox = pr.alpha > 0.0;
  const Eigen::VectorXd& lo = pr.v_min;
  const Eigen::VectorXd& hi = pr.v_max;
  double t = 1.0;
  for (int ls = 0; ls < settings.max_line_search_steps; ++ls, t *= 0.5) {
    bool moved = false;
    double data = 0.0, smooth = 0.0, px = 0.0, gts = 0.0, s_prev = 0.0;
    for (Eigen::Index k = 0; k < n; ++k) {
      double vtk;
      if (t == 1.0 && state[k] < 0) vtk = lo[k];
      else if (t == 1.0 && state[k] > 0) vtk = hi[k];
      else vtk = std::clamp(v[k] + t * p[k], lo[k], hi[k]);
      vt[k] = vtk;
      const double sk = vtk - v[k];
      moved = moved || sk != 0.0;
      gts += g[k] * sk;
      const double d = f[k] * PowerMinusOne(sk / v[k], a);
      df[k] = d;
      data += pr.weights[k] * d * (d - 2.0 * r[k]);
      if (k > 0) {
        const double ds = sk - s_prev;
        smooth += ds * (2.0 * (v[k] - v[k - 1]) + ds);
      }
      if (prox) px += sk * (2.0 * (v[k] - pr.v_prev[k]) + sk);
      s_prev = sk;
    }
    if (!moved) return false;
    const double delta = data + pr.beta * smooth + pr.alpha * px;
    ++info->function_evaluations;
    if (Finite(delta) && delta <= settings.armijo_c1 * gts && gts < 0.0) return true;
  }
  return false;
}

SpeedSolveStatus SpeedOptimizer::Workspace::SolveActiveSet(const SpeedProblem& pr, SpeedSolveInfo* info) {
  for (Eigen::Index k = 0; k < n; ++k) {
    f[k] = Deposit(pr.a, pr.b, v[k]);
    r[k] = pr.dh_target[k] - f[k];
  }
  info->function_evaluations = 1;
  double kkt = Prepare(pr, false);
  const double kkt_start = kkt;
  if (!Finite(ObjectiveFromResiduals(pr))) return SpeedSolveStatus::kNumericalError;
  const bool warm = settings.warm_start_active_set && has_prev_state;
  for (Eigen::Index k = 0; k < n; ++k) {
    if (warm) {
      state[k] = prev_state[k];
    } else {
      state[k] = (v[k] <= pr.v_min[k] && g[k] > 0.0) ? -1 : ((v[k] >= pr.v_max[k] && g[k] < 0.0) ? +1 : 0);
    }
  }
  off.setConstant(-2.0 * pr.beta);
  SpeedSolveStatus status = SpeedSolveStatus::kMaxIterations;
  for (int iter = 0;; ++iter) {
    if (!Finite(kkt)) {
      status = SpeedSolveStatus::kNumericalError;
      break;
    }
    if (kkt <= settings.kkt_tolerance) {
      status = SpeedSolveStatus::kSolved;
      break;
    }
    if (iter >= settings.max_iterations) {
      status = SpeedSolveStatus::kMaxIterations;
      break;
    }
    info->iterations = iter + 1;
    // Far from the solution the convexified (Gauss-Newton) model takes the better steps; near it the
    // exact Hessian converges quadratically.
    const bool exact = settings.second_order_term && !(kkt > settings.exact_hessian_below * kkt_start);
    ComputeStep(exact, info);
    // No descent direction, or no sufficient decrease along it: progress has stopped here.
    if (!(g.dot(p) < 0.0) || !LineSearch(pr, info)) {
      status = kkt <= settings.kkt_tolerance_inaccurate ? SpeedSolveStatus::kSolvedInaccurate
                                                        : SpeedSolveStatus::kLineSearchFailed;
      break;
    }
    kkt = Prepare(pr, true);
  }
  // Report the objective and KKT residual of the returned point from scratch (true gradient).
  info->objective = SpeedObjectiveAndGradient(pr, v, g);
  info->kkt_residual = ProjectedGradientResidual(pr, v, g);
  if (status == SpeedSolveStatus::kSolved && !(info->kkt_residual <= settings.kkt_tolerance))
    status = info->kkt_residual <= settings.kkt_tolerance_inaccurate ? SpeedSolveStatus::kSolvedInaccurate
                                                                     : SpeedSolveStatus::kLineSearchFailed;
  return status;
}

void SpeedOptimizer::Workspace::WriteSolution(const SpeedProblem& pr, SpeedSolution* solution) {
  for (Eigen::Index k = 0; k < n; ++k) {
    const double vk = std::clamp(v[k], pr.v_min[k], pr.v_max[k]);
    solution->v[k] = vk;
    solution->active[k] = vk <= pr.v_min[k] ? -1 : (vk >= pr.v_max[k] ? +1 : 0);
  }
  prev_state = solution->active;
  has_prev_state = true;
}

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

SpeedSolveStatus SpeedOptimizer::Solve(const SpeedProblem& problem, const Eigen::Ref<const Eigen::VectorXd>& v0,
                                       SpeedSolution* solution) {
  const Clock::time_point t0 = Clock::now();
  Workspace& w = *ws_;
  if (solution == nullptr) return SpeedSolveStatus::kInvalidInput;
  SpeedSolveInfo& info = solution->info;
  info = SpeedSolveInfo{};
  auto finish = [&](SpeedSolveStatus status) {
    info.status = status;
    info.solve_time = Seconds(t0);
    return status;
  };
  const Eigen::Index n = w.n;
  if (problem.size() != n || solution->v.size() != n || solution->active.size() != n)
    return finish(SpeedSolveStatus::kInvalidInput);
  if (!CheckSpeedProblem(problem).ok()) return finish(SpeedSolveStatus::kInvalidInput);
  if (!CheckInitialSpeeds(problem, v0).ok()) {
    DefaultInitialSpeeds(problem, solution->v);
    solution->active.setZero();
    return finish(SpeedSolveStatus::kInvalidInput);
  }
  for (Eigen::Index k = 0; k < n; ++k) w.v[k] = std::clamp(v0[k], problem.v_min[k], problem.v_max[k]);
  const SpeedSolveStatus status = w.settings.solver == SpeedSolverKind::kActiveSet
                                      ? w.SolveActiveSet(problem, &info)
                                      : SolveSpeedProblemWithNlopt(problem, w.settings, w.v, w.g, &info);
  w.WriteSolution(problem, solution);
  return finish(status);
}

}  // namespace arcloop
