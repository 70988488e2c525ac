#pragma once
// TridiagonalBoxQp: the box-constrained QP that each Newton step of SpeedOptimizer solves
// (speed_optimizer.h), usable on its own (arcloop.core.solve_tridiagonal_box_qp).
//
//   min_p  g^T p + 1/2 p^T H p,   lower <= p <= upper,   H = tridiag(off, diag, off)
//
// Units are the caller's (SpeedOptimizer: p a speed step [mm/s], g [objective/(mm/s)]).
// Method: a primal-dual active-set method (Hintermueller-Ito-Kunisch): each iteration fixes the
// guessed active bounds, solves the free part with one O(n) Thomas sweep, and moves every bound
// whose multiplier or feasibility is violated, several at a time. Finite convergence for M-matrices
// (diag > 0, off <= 0, diagonally dominant), which is what SpeedOptimizer passes. From a poor guess a
// strongly coupled chain's active blocks shrink by one index per edge and iteration, so when the
// active-set method has not converged after a short budget, a primal-dual interior-point solve (at
// most 80 O(n) Thomas solves) supplies the active-set guess and the active-set method finishes
// exactly from there (crossover).
//
// Workspace sized at construction; Solve() allocates nothing, never throws and takes no lock.
#include <Eigen/Core>

#include <cstdint>

namespace arcloop {

class TridiagonalBoxQp {
 public:
  /// Copyable and movable (the workspace is plain vectors).
  TridiagonalBoxQp() = default;
  /// Allocates the workspace for n >= 1 unknowns (throws InvalidArgument otherwise).
  explicit TridiagonalBoxQp(int n);
  int size() const { return static_cast<int>(cp_.size()); }

  /// Per-bound state of the active set: -1 at the lower bound, 0 free, +1 at the upper bound.
  using ActiveSet = Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1>;

  /// Result of Solve().
  struct Result {
    bool converged{false};       ///< active set stable and every pivot positive
    bool positive_pivots{true};  ///< false: the free block of H is not positive definite
    int iterations{0};           ///< active-set iterations
    int bound_changes{0};        ///< active-set changes summed over the iterations
    int interior_point_iterations{0};  ///< 0 unless the interior-point crossover ran
  };

  /// Solves the QP. `state` is the active set in (warm start) and out. `p` receives the solution,
  /// clamped into [lower, upper]. All vectors have size n; off has n-1 entries (or any size when
  /// n == 1). Requires lower <= upper. Real time: no allocation, throw or lock.
  Result Solve(const Eigen::Ref<const Eigen::VectorXd>& diag, const Eigen::Ref<const Eigen::VectorXd>& off,
               const Eigen::Ref<const Eigen::VectorXd>& g, const Eigen::Ref<const Eigen::VectorXd>& lower,
               const Eigen::Ref<const Eigen::VectorXd>& upper, int max_iterations, Eigen::Ref<ActiveSet> state,
               Eigen::Ref<Eigen::VectorXd> p);

 private:
  static constexpr int kPdasFirstBudget = 12;
  static constexpr int kInteriorPointMaxIterations = 80;
  Result Pdas(const Eigen::Ref<const Eigen::VectorXd>& diag, const Eigen::Ref<const Eigen::VectorXd>& off,
              const Eigen::Ref<const Eigen::VectorXd>& g, const Eigen::Ref<const Eigen::VectorXd>& lower,
              const Eigen::Ref<const Eigen::VectorXd>& upper, int max_iterations, Eigen::Ref<ActiveSet> state,
              Eigen::Ref<Eigen::VectorXd> p);
  bool InteriorPoint(const Eigen::Ref<const Eigen::VectorXd>& diag, const Eigen::Ref<const Eigen::VectorXd>& off,
                     const Eigen::Ref<const Eigen::VectorXd>& g, const Eigen::Ref<const Eigen::VectorXd>& lower,
                     const Eigen::Ref<const Eigen::VectorXd>& upper, int* iterations);
  Eigen::VectorXd cp_, dp_;                            // Thomas sweep coefficients
  Eigen::VectorXd sl_, su_, zl_, zu_, dd_, rhs_, dx_;  // interior-point iterate and step
};

}  // namespace arcloop
