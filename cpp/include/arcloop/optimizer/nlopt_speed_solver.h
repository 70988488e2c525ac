#pragma once
// The NLopt reference solvers of the speed-profile problem (SpeedSolverKind::kNlopt*): the same
// problem, settings, status and info as SpeedOptimizer's active-set path (speed_optimizer.h), which
// calls this when settings.solver is not kActiveSet. Units: speeds [mm/s], F in objective units.
// Not real time: NLopt allocates; meant for tests and benchmarks.
#include <Eigen/Core>

#include "arcloop/optimizer/speed_optimizer.h"

namespace arcloop {

/// Minimises F (speed_optimizer.h) over the box [v_min, v_max] with NLopt's bounded algorithm for
/// settings.solver (LD_TNEWTON_PRECOND_RESTART, LD_SLSQP, LD_MMA; LD_LBFGS otherwise), stopped by
/// nlopt_ftol_rel, nlopt_xtol_rel and nlopt_max_evaluations.
/// `problem` must pass CheckSpeedProblem. `v` [mm/s]: in, the start (within the bounds); out, the
/// answer, clamped into the bounds (an entry NLopt left non-finite is reset to its start).
/// `gradient`: scratch of size n. Fills info->iterations and info->function_evaluations (both the
/// objective evaluations), info->objective and info->kkt_residual at the returned v (status and
/// solve_time are the caller's) and returns kSolved when the KKT residual is within kkt_tolerance,
/// else the status NLopt's result code maps to (kMaxIterations, kSolvedInaccurate, kLineSearchFailed,
/// kNumericalError). When NLopt cannot be set up it returns kNumericalError and leaves v and *info.
SpeedSolveStatus SolveSpeedProblemWithNlopt(const SpeedProblem& problem, const SpeedOptimizerSettings& settings,
                                            Eigen::Ref<Eigen::VectorXd> v, Eigen::Ref<Eigen::VectorXd> gradient,
                                            SpeedSolveInfo* info);

}  // namespace arcloop
