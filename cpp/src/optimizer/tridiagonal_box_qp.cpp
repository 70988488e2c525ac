// TridiagonalBoxQp (see tridiagonal_box_qp.h for the problem and the method).
#include "arcloop/optimizer/tridiagonal_box_qp.h"

#include <algorithm>
#include <cmath>

#include "arcloop/util/throw.h"

namespace arcloop {

TridiagonalBoxQp::TridiagonalBoxQp(int n) {
  ARCLOOP_THROW_UNLESS(n >= 1, "TridiagonalBoxQp: n must be >= 1, got ", n);
  for (Eigen::VectorXd* x : {&cp_, &dp_, &sl_, &su_, &zl_, &zu_, &dd_, &rhs_, &dx_}) x->setZero(n);
}

TridiagonalBoxQp::Result TridiagonalBoxQp::Solve(
    const Eigen::Ref<const Eigen::VectorXd>& diag, const Eigen::Ref<const Eigen::VectorXd>& off,
    const Eigen::Ref<const Eigen::VectorXd>& g, const Eigen::Ref<const Eigen::VectorXd>& lower,
    const Eigen::Ref<const Eigen::VectorXd>& upper, int max_iterations,
    Eigen::Ref<ActiveSet> state, Eigen::Ref<Eigen::VectorXd> p) {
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
    Eigen::Ref<ActiveSet> state, Eigen::Ref<Eigen::VectorXd> p) {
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

}  // namespace arcloop
