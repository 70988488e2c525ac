#pragma once
// Speed-profile optimizer: the per-layer correction problem of docs/process.md, control law, solved exactly.
//
//   minimise   F(v) = sum_k w_k (dh_k - f(v_k))^2 + beta * sum_k (v_{k+1} - v_k)^2
//                     + alpha * sum_k (v_k - vp_k)^2
//   subject to v_min_k <= v_k <= v_max_k,        f(v) = exp(b) * v^a,  a < 0
//
// i.e. ||W^(1/2) (dh - f(v))||^2 + beta ||D v||^2 + alpha ||v - v_prev||^2 with D the first-difference
// matrix. Quantities: v torch speed per segment [mm/s]; dh target height increment per segment [mm];
// w >= 0 per-segment weight [1] (0: no measurement, the segment only follows its neighbours);
// beta [mm^2 / (mm/s)^2] = 1/dv_max^2 in the lab's units; alpha [mm^2 / (mm/s)^2].
//
// Method (kActiveSet): a Newton / Gauss-Newton SQP outer loop. Each iteration forms the tridiagonal
// Hessian model H = 2 W c + 2 beta D^T D + 2 alpha I with c the exact curvature f'^2 - r f'' near the
// solution (quadratic convergence; if that H is not positive definite on the free set, or gives no
// descent, the step is recomputed with the convexified model) and the convexified curvature
// max(f'^2 - r f'', f'^2) far from it (a symmetric M-matrix, better steps from a poor start); solves
// the box-constrained QP
//   min g^T p + 1/2 p^T H p,  v_min - v <= p <= v_max - v
// with a primal-dual active-set method (TridiagonalBoxQp, tridiagonal_box_qp.h: several bound changes
// per iteration, one O(n) Thomas solve per iteration, warm-started from the previous active set), then
// an Armijo backtracking line search on the true objective (its decrease evaluated without
// cancellation). It stops when the projected-gradient KKT residual of the TRUE objective,
// max_k |P(v - g) - v|_k, is below the tolerance.
//
// Model/data split (Pinocchio/OSQP style): SpeedProblem is the data, SpeedOptimizerSettings the
// settings, SpeedOptimizer owns the workspace sized once at construction. Solve() with the active-set
// solver allocates nothing, never throws and never locks (real-time safe); the NLopt reference solvers
// (kNlopt*, nlopt_speed_solver.h) allocate inside NLopt and are meant for tests and benchmarks.
//
// Guarantee: whatever the status, the returned v satisfies v_min <= v <= v_max. Exception: kInvalidInput
// with an invalid problem leaves v untouched (the bounds themselves may be invalid); with a valid problem
// and an invalid v0, v is the default start (feasible). When the solver cannot converge it returns the
// best feasible point it found and says so.
#include <Eigen/Core>

#include <cstdint>
#include <memory>

namespace arcloop {

/// Outcome of a solve (after OSQP's status values).
enum class SpeedSolveStatus {
  kSolved,             ///< KKT residual <= kkt_tolerance
  kSolvedInaccurate,   ///< stopped (no further progress possible) with KKT residual <= kkt_tolerance_inaccurate
  kMaxIterations,      ///< iteration/evaluation limit reached; best feasible point returned
  kLineSearchFailed,   ///< no decrease along the step and KKT residual still large; best point returned
  kNumericalError,     ///< non-finite values appeared or the reference solver failed; best point returned
  kInvalidInput,       ///< the problem or initial guess violates a precondition (see CheckSpeedProblem)
  kUnsolved,           ///< Solve() has not been called
};

/// "solved", "solved_inaccurate", "max_iterations", "line_search_failed", "numerical_error",
/// "invalid_input", "unsolved".
const char* ToString(SpeedSolveStatus status);

/// Which algorithm solves the problem.
enum class SpeedSolverKind {
  kActiveSet,     ///< Newton/Gauss-Newton SQP + tridiagonal primal-dual active-set QP (the default)
  kNloptLbfgs,    ///< NLopt LD_LBFGS with bounds (the reference solver of the tests)
  kNloptTnewton,  ///< NLopt LD_TNEWTON_PRECOND_RESTART with bounds
  kNloptSlsqp,    ///< NLopt LD_SLSQP (dense: O(n^2) memory, small n only)
  kNloptMma,      ///< NLopt LD_MMA
};

/// Settings with named defaults. kkt_* are absolute, in objective units per mm/s.
struct SpeedOptimizerSettings {
  SpeedSolverKind solver{SpeedSolverKind::kActiveSet};
  double kkt_tolerance{1e-10};             ///< solved when max_k |P(v - g) - v|_k <= this
  double kkt_tolerance_inaccurate{1e-5};   ///< kSolvedInaccurate threshold when progress stops
  int max_iterations{100};                 ///< outer (Newton) iterations
  int max_qp_iterations{200};              ///< active-set iterations per QP (interior point after 12)
  int max_line_search_steps{60};           ///< backtracking halvings per outer iteration
  double armijo_c1{1e-4};                  ///< sufficient-decrease constant
  bool second_order_term{true};            ///< use the exact Hessian (with r f'') where it is safe
  /// The exact Hessian is used once the KKT residual is below this fraction of its value at the start
  /// (before: the convexified Gauss-Newton model, which takes better steps far from the solution).
  double exact_hessian_below{0.1};
  bool warm_start_active_set{true};        ///< start the first QP from the previous solve's active set
  double nlopt_ftol_rel{1e-15};            ///< NLopt relative objective tolerance
  double nlopt_xtol_rel{1e-13};            ///< NLopt relative step tolerance
  int nlopt_max_evaluations{200000};       ///< NLopt objective/gradient evaluations
};

/// The problem data, sized once. Index k is the segment along the layer's torch path.
struct SpeedProblem {
  SpeedProblem() = default;
  /// Allocates vectors of length n: dh 0, weights 1, bounds 3..17 mm/s, v_prev 0.
  explicit SpeedProblem(int n);
  int size() const { return static_cast<int>(dh_target.size()); }
  /// Sets every segment's bounds to [v_min, v_max] [mm/s].
  void SetBounds(double v_min_all, double v_max_all);

  Eigen::VectorXd dh_target;  ///< target height increment per segment [mm]
  Eigen::VectorXd weights;    ///< per-segment weight >= 0 [1]; 0 = no measurement for that segment
  Eigen::VectorXd v_min;      ///< lower speed bound per segment [mm/s], > 0
  Eigen::VectorXd v_max;      ///< upper speed bound per segment [mm/s], > v_min
  Eigen::VectorXd v_prev;     ///< reference speeds of the alpha term [mm/s] (used when alpha > 0)
  double a{-0.37};            ///< process model exponent, ln dh = a ln v + b; must be < 0
  double b{1.215};            ///< process model intercept [ln mm]
  double beta{0.0};           ///< smoothness weight >= 0 [mm^2/(mm/s)^2]
  double alpha{0.0};          ///< weight of ||v - v_prev||^2, >= 0 [mm^2/(mm/s)^2]
};

/// Counters and figures of the last solve (after OSQP's info struct).
struct SpeedSolveInfo {
  SpeedSolveStatus status{SpeedSolveStatus::kUnsolved};
  int iterations{0};            ///< outer iterations (NLopt: objective evaluations)
  int qp_iterations{0};         ///< active-set iterations summed over the QPs
  int bound_changes{0};         ///< active-set changes summed over the QPs
  int interior_point_iterations{0};  ///< interior-point iterations of the QPs' crossover (0 when not needed)
  int function_evaluations{0};  ///< objective evaluations (line-search trials included)
  int hessian_fallbacks{0};     ///< QPs re-solved with the Gauss-Newton curvature
  double objective{0.0};        ///< F(v) at the returned point
  double kkt_residual{0.0};     ///< max_k |P(v - g) - v|_k at the returned point (true gradient)
  double solve_time{0.0};       ///< wall time of Solve() [s]
};

/// The answer: speeds, which bounds are active, the info.
struct SpeedSolution {
  SpeedSolution() = default;
  explicit SpeedSolution(int n);
  bool converged() const { return info.status == SpeedSolveStatus::kSolved; }

  Eigen::VectorXd v;  ///< speeds [mm/s], always within the bounds (unless kInvalidInput)
  /// Per segment: -1 at v_min, +1 at v_max, 0 strictly inside.
  Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1> active;
  SpeedSolveInfo info;
};

/// The first precondition a problem violates, or ok(). Strings are static (no allocation).
struct SpeedProblemCheck {
  const char* argument{nullptr};  ///< "dh_target", "v_min", ... (nullptr when ok)
  const char* message{nullptr};   ///< what is wrong, e.g. "is not finite"
  int index{-1};                  ///< offending element, -1 for scalars and sizes
  double value{0.0};              ///< offending value
  bool ok() const { return argument == nullptr; }
};

/// Checks sizes (all vectors of the same length n >= 1), finiteness, a < 0, beta, alpha >= 0,
/// weights >= 0, 0 < v_min < v_max, and v_prev finite and > 0 when alpha > 0. Allocation-free.
SpeedProblemCheck CheckSpeedProblem(const SpeedProblem& problem);
/// Checks an initial guess v0 [mm/s]: size n, finite, > 0 (argument "v0"). Allocation-free.
SpeedProblemCheck CheckInitialSpeeds(const SpeedProblem& problem, const Eigen::Ref<const Eigen::VectorXd>& v0);

/// F(v) (see the header comment). Allocation-free; v must have the problem's size.
double SpeedObjective(const SpeedProblem& problem, const Eigen::Ref<const Eigen::VectorXd>& v);
/// F(v) and its gradient into *gradient (resized by the caller). Allocation-free.
double SpeedObjectiveAndGradient(const SpeedProblem& problem, const Eigen::Ref<const Eigen::VectorXd>& v,
                                 Eigen::Ref<Eigen::VectorXd> gradient);
/// max_k |clamp(v_k - g_k, v_min_k, v_max_k) - v_k|: zero exactly at a KKT point of the box problem.
double ProjectedGradientResidual(const SpeedProblem& problem, const Eigen::Ref<const Eigen::VectorXd>& v,
                                 const Eigen::Ref<const Eigen::VectorXd>& gradient);
/// The closed-form unconstrained inverse f^-1(dh) = exp((ln dh - b)/a) clamped into the bounds (dh <= 0
/// maps to v_max); the default initial guess. Allocation-free.
void DefaultInitialSpeeds(const SpeedProblem& problem, Eigen::Ref<Eigen::VectorXd> v);

/// The solver: settings + workspace sized for n segments at construction.
class SpeedOptimizer {
 public:
  SpeedOptimizer(const SpeedOptimizer&) = delete;
  SpeedOptimizer& operator=(const SpeedOptimizer&) = delete;
  SpeedOptimizer(SpeedOptimizer&&) noexcept;
  SpeedOptimizer& operator=(SpeedOptimizer&&) noexcept;
  ~SpeedOptimizer();

  /// Allocates the workspace for n >= 1 segments (throws InvalidArgument otherwise).
  explicit SpeedOptimizer(int n, const SpeedOptimizerSettings& settings = {});

  int size() const;
  const SpeedOptimizerSettings& settings() const;
  /// Settings may be changed between solves (no re-allocation).
  SpeedOptimizerSettings& mutable_settings();

  /// Solves from the initial guess v0 [mm/s] (clamped into the bounds; e.g. the previous layer's answer or
  /// the nominal speeds). Writes *solution (which must be sized n, see SpeedSolution(int)) and returns its
  /// status. Active-set solver: real-time safe (no allocation, throw or lock).
  SpeedSolveStatus Solve(const SpeedProblem& problem, const Eigen::Ref<const Eigen::VectorXd>& v0,
                         SpeedSolution* solution);
  /// Solves from DefaultInitialSpeeds(problem).
  SpeedSolveStatus Solve(const SpeedProblem& problem, SpeedSolution* solution);

  /// Forgets the active set kept for warm starts (the next solve starts from v0's bounds only).
  void ResetWarmStart();

 private:
  struct Workspace;
  std::unique_ptr<Workspace> ws_;
};

}  // namespace arcloop
