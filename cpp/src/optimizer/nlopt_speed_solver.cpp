// The NLopt reference solvers of the speed-profile problem (see nlopt_speed_solver.h).
#include "arcloop/optimizer/nlopt_speed_solver.h"

#include <nlopt.h>

#include <algorithm>
#include <cmath>

namespace arcloop {

namespace {

nlopt_algorithm NloptAlgorithmOf(SpeedSolverKind kind) {
  switch (kind) {
    case SpeedSolverKind::kNloptTnewton: return NLOPT_LD_TNEWTON_PRECOND_RESTART;
    case SpeedSolverKind::kNloptSlsqp: return NLOPT_LD_SLSQP;
    case SpeedSolverKind::kNloptMma: return NLOPT_LD_MMA;
    default: return NLOPT_LD_LBFGS;
  }
}

struct NloptContext {
  const SpeedProblem* problem;
  int evaluations;
};

double NloptObjective(unsigned n, const double* x, double* grad, void* data) {
  auto* ctx = static_cast<NloptContext*>(data);
  ++ctx->evaluations;
  Eigen::Map<const Eigen::VectorXd> xv(x, n);
  if (grad) {
    Eigen::Map<Eigen::VectorXd> gv(grad, n);
    return SpeedObjectiveAndGradient(*ctx->problem, xv, gv);
  }
  return SpeedObjective(*ctx->problem, xv);
}

// The status of an NLopt run whose answer has the KKT residual `kkt` (OSQP-style, see SpeedSolveStatus).
SpeedSolveStatus StatusOf(nlopt_result result, double kkt, const SpeedOptimizerSettings& settings) {
  if (kkt <= settings.kkt_tolerance) return SpeedSolveStatus::kSolved;
  if (result == NLOPT_MAXEVAL_REACHED || result == NLOPT_MAXTIME_REACHED) return SpeedSolveStatus::kMaxIterations;
  if (result > 0 || result == NLOPT_ROUNDOFF_LIMITED)
    return kkt <= settings.kkt_tolerance_inaccurate ? SpeedSolveStatus::kSolvedInaccurate
                                                    : SpeedSolveStatus::kLineSearchFailed;
  return SpeedSolveStatus::kNumericalError;
}

}  // namespace

SpeedSolveStatus SolveSpeedProblemWithNlopt(const SpeedProblem& problem, const SpeedOptimizerSettings& settings,
                                            Eigen::Ref<Eigen::VectorXd> v, Eigen::Ref<Eigen::VectorXd> gradient,
                                            SpeedSolveInfo* info) {
  const Eigen::Index n = v.size();
  const Eigen::VectorXd& lo = problem.v_min;
  const Eigen::VectorXd& hi = problem.v_max;
  const Eigen::VectorXd start = v;
  NloptContext ctx{&problem, 0};
  nlopt_opt opt = nlopt_create(NloptAlgorithmOf(settings.solver), static_cast<unsigned>(n));
  if (opt == nullptr) return SpeedSolveStatus::kNumericalError;
  nlopt_set_lower_bounds(opt, lo.data());
  nlopt_set_upper_bounds(opt, hi.data());
  nlopt_set_min_objective(opt, &NloptObjective, &ctx);
  nlopt_set_ftol_rel(opt, settings.nlopt_ftol_rel);
  nlopt_set_xtol_rel(opt, settings.nlopt_xtol_rel);
  nlopt_set_maxeval(opt, settings.nlopt_max_evaluations);
  double fmin = 0.0;
  const nlopt_result result = nlopt_optimize(opt, v.data(), &fmin);
  nlopt_destroy(opt);
  for (Eigen::Index k = 0; k < n; ++k) {
    if (!std::isfinite(v[k])) v[k] = start[k];
    v[k] = std::clamp(v[k], lo[k], hi[k]);
  }
  // Judged by the same KKT measure as the active-set path, from scratch (true gradient).
  info->objective = SpeedObjectiveAndGradient(problem, v, gradient);
  info->kkt_residual = ProjectedGradientResidual(problem, v, gradient);
  info->iterations = ctx.evaluations;
  info->function_evaluations = ctx.evaluations;
  return StatusOf(result, info->kkt_residual, settings);
}

}  // namespace arcloop
