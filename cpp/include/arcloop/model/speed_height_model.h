#pragma once
// The process model at a fixed wire feed rate (docs/process.md, control law): bead height
// dh = exp(b) * v^a, i.e. ln dh = a ln v + b with a < 0, so the inverse speed(dh) is unique.
//
// Units: torch speed v in mm/s, bead height (layer increment) dh in mm; a is dimensionless,
// b is ln(mm) at v = 1 mm/s. The fit works in log space on (ln v, ln dh).
#include <Eigen/Core>

#include <vector>

namespace arcloop {

/// Immutable process model dh = exp(b) v^a. Copyable.
class SpeedHeightModel {
 public:
  SpeedHeightModel(const SpeedHeightModel&) = default;
  SpeedHeightModel& operator=(const SpeedHeightModel&) = default;

  /// `a` < 0 (height falls with speed) and finite `b`; throws InvalidArgument otherwise.
  SpeedHeightModel(double a, double b);

  double a() const { return a_; }
  double b() const { return b_; }

  /// Bead height (mm) at torch speed v (mm/s, > 0; a non-positive v gives NaN).
  double height(double v_mm_s) const;
  /// Torch speed (mm/s) giving bead height dh (mm, > 0; a non-positive dh gives NaN).
  double speed(double dh_mm) const;
  /// d(height)/d(v) at v (mm per mm/s): a * height(v) / v.
  double height_derivative(double v_mm_s) const;
  Eigen::VectorXd height(const Eigen::VectorXd& v_mm_s) const;
  Eigen::VectorXd speed(const Eigen::VectorXd& dh_mm) const;

  /// The height range [dh_min, dh_max] (mm) the speed range [v_min, v_max] (mm/s) maps to:
  /// dh_min = height(v_max), dh_max = height(v_min). Throws unless 0 < v_min < v_max.
  Eigen::Vector2d HeightBounds(double v_min_mm_s, double v_max_mm_s) const;

 private:
  double a_;
  double b_;
};

struct SpeedHeightFitOptions {
  /// Robust: start from a repeated-median line (50% breakdown), then repeatedly reject points
  /// whose log residual exceeds `outlier_threshold` robust standard deviations
  /// (1.4826 * median |residual|) and refit by least squares on the rest, until the set is stable.
  bool robust = true;
  double outlier_threshold = 3.5;
  int max_iterations = 20;
  /// The repeated median is O(n^2): above this many points its starting line comes from a fixed-seed
  /// random sample of this many (still 50% breakdown in expectation); the rejection and the final
  /// least squares use every point, so the fit stays O(n) per round.
  int max_exact_points = 4000;
};

/// A fitted model with its statistics (all in log space, on the points used).
struct SpeedHeightFit {
  SpeedHeightModel model{-1.0, 0.0};
  double a_stderr = 0;           ///< standard error of a
  double b_stderr = 0;           ///< standard error of b
  double r2 = 0;                 ///< coefficient of determination of ln dh on ln v
  double residual_std = 0;       ///< sqrt(RSS / (n_used - 2)), ln units
  int n_used = 0;                ///< points in the final least-squares fit
  std::vector<int> outliers;     ///< 0-based indices of the rejected points (ascending)
  std::vector<int> used;         ///< 0-based indices of the points used (ascending)
  int iterations = 0;            ///< rejection/refit rounds (0 for plain least squares)
};

/// Fits ln dh = a ln v + b to calibration pairs (v mm/s, dh mm; same sizes, >= 3 pairs, all > 0,
/// at least two distinct speeds). Throws InvalidArgument naming the bad input, or when the fitted
/// a is not negative.
SpeedHeightFit FitSpeedHeight(const Eigen::VectorXd& v_mm_s, const Eigen::VectorXd& dh_mm,
                              const SpeedHeightFitOptions& options = {});

/// Ordinary least squares on the given subset of indices (empty = all points); `outliers`
/// lists the points left out.
SpeedHeightFit FitSpeedHeightOls(const Eigen::VectorXd& v_mm_s, const Eigen::VectorXd& dh_mm,
                                 const std::vector<int>& subset = {});

}  // namespace arcloop
