// The speed -> bead height model and its (robust) fit; see arcloop/speed_height_model.h.
#include "arcloop/model/speed_height_model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "arcloop/util/throw.h"

namespace arcloop {

namespace {

double Median(std::vector<double> x) {
  const size_t n = x.size();
  std::nth_element(x.begin(), x.begin() + n / 2, x.end());
  const double hi = x[n / 2];
  if (n % 2 == 1) return hi;
  return 0.5 * (hi + *std::max_element(x.begin(), x.begin() + n / 2));
}

void CheckData(const Eigen::VectorXd& v, const Eigen::VectorXd& dh) {
  ARCLOOP_THROW_UNLESS(v.size() == dh.size(), "speed-height fit: v has ", v.size(), " values but dh has ", dh.size());
  ARCLOOP_THROW_UNLESS(v.size() >= 3, "speed-height fit: needs at least 3 pairs, got ", v.size());
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    ARCLOOP_THROW_UNLESS(std::isfinite(v[i]) && v[i] > 0, "speed-height fit: row ", i, ": speed v = ", v[i],
                         " mm/s must be positive");
    ARCLOOP_THROW_UNLESS(std::isfinite(dh[i]) && dh[i] > 0, "speed-height fit: row ", i, ": height dh = ", dh[i],
                         " mm must be positive");
  }
}

// Least squares of y = a x + b on `idx`, with statistics.
SpeedHeightFit Ols(const Eigen::VectorXd& x, const Eigen::VectorXd& y, const std::vector<int>& idx) {
  const int n = static_cast<int>(idx.size());
  ARCLOOP_THROW_UNLESS(n >= 3, "speed-height fit: needs at least 3 points in the fit, got ", n);
  double mx = 0, my = 0;
  for (int i : idx) {
    mx += x[i];
    my += y[i];
  }
  mx /= n;
  my /= n;
  double sxx = 0, sxy = 0, syy = 0;
  for (int i : idx) {
    sxx += (x[i] - mx) * (x[i] - mx);
    sxy += (x[i] - mx) * (y[i] - my);
    syy += (y[i] - my) * (y[i] - my);
  }
  ARCLOOP_THROW_UNLESS(sxx > 1e-12, "speed-height fit: the points used need at least two distinct speeds");
  const double a = sxy / sxx;
  const double b = my - a * mx;
  double rss = 0;
  for (int i : idx) rss += std::pow(y[i] - (a * x[i] + b), 2);
  ARCLOOP_THROW_UNLESS(a < 0, "speed-height fit: the fitted exponent a = ", a,
                       " is not negative (height must fall with speed)");
  SpeedHeightFit fit;
  fit.model = SpeedHeightModel(a, b);
  const double s2 = n > 2 ? rss / (n - 2) : 0.0;
  fit.residual_std = std::sqrt(s2);
  fit.a_stderr = std::sqrt(s2 / sxx);
  fit.b_stderr = std::sqrt(s2 * (1.0 / n + mx * mx / sxx));
  fit.r2 = syy > 0 ? 1.0 - rss / syy : 1.0;
  fit.n_used = n;
  fit.used = idx;
  std::sort(fit.used.begin(), fit.used.end());
  for (int i = 0, k = 0; i < x.size(); ++i) {
    if (k < n && fit.used[k] == i) {
      ++k;
    } else {
      fit.outliers.push_back(i);
    }
  }
  return fit;
}

}  // namespace

SpeedHeightModel::SpeedHeightModel(double a, double b) : a_(a), b_(b) {
  ARCLOOP_THROW_UNLESS(std::isfinite(a) && a < 0, "SpeedHeightModel: a = ", a,
                       " must be negative (bead height falls with torch speed)");
  ARCLOOP_THROW_UNLESS(std::isfinite(b), "SpeedHeightModel: b = ", b, " must be finite");
}

double SpeedHeightModel::height(double v) const {
  return v > 0 ? std::exp(a_ * std::log(v) + b_) : std::numeric_limits<double>::quiet_NaN();
}

double SpeedHeightModel::speed(double dh) const {
  return dh > 0 ? std::exp((std::log(dh) - b_) / a_) : std::numeric_limits<double>::quiet_NaN();
}

double SpeedHeightModel::height_derivative(double v) const { return a_ * height(v) / v; }

Eigen::VectorXd SpeedHeightModel::height(const Eigen::VectorXd& v) const {
  return v.unaryExpr([this](double x) { return height(x); });
}

Eigen::VectorXd SpeedHeightModel::speed(const Eigen::VectorXd& dh) const {
  return dh.unaryExpr([this](double x) { return speed(x); });
}

Eigen::Vector2d SpeedHeightModel::HeightBounds(double v_min, double v_max) const {
  ARCLOOP_THROW_UNLESS(std::isfinite(v_min) && v_min > 0, "speed bounds: v_min = ", v_min,
                       " mm/s must be positive");
  ARCLOOP_THROW_UNLESS(std::isfinite(v_max) && v_max > v_min, "speed bounds: v_max = ", v_max,
                       " mm/s must be above v_min = ", v_min, " mm/s");
  return Eigen::Vector2d(height(v_max), height(v_min));
}

SpeedHeightFit FitSpeedHeightOls(const Eigen::VectorXd& v, const Eigen::VectorXd& dh, const std::vector<int>& subset) {
  CheckData(v, dh);
  std::vector<int> idx = subset;
  if (idx.empty()) {
    for (int i = 0; i < v.size(); ++i) idx.push_back(i);
  }
  std::sort(idx.begin(), idx.end());
  ARCLOOP_THROW_UNLESS(std::adjacent_find(idx.begin(), idx.end()) == idx.end(),
                       "speed-height fit: the subset repeats an index");
  for (int i : idx) {
    ARCLOOP_THROW_UNLESS(i >= 0 && i < v.size(), "speed-height fit: subset index ", i, " is outside 0..",
                         v.size() - 1);
  }
  return Ols(v.array().log().matrix(), dh.array().log().matrix(), idx);
}

SpeedHeightFit FitSpeedHeight(const Eigen::VectorXd& v, const Eigen::VectorXd& dh,
                              const SpeedHeightFitOptions& options) {
  if (!options.robust) return FitSpeedHeightOls(v, dh);
  CheckData(v, dh);
  ARCLOOP_THROW_UNLESS(options.outlier_threshold > 0, "speed-height fit: outlier_threshold = ",
                       options.outlier_threshold, " must be positive");
  const Eigen::VectorXd x = v.array().log().matrix();
  const Eigen::VectorXd y = dh.array().log().matrix();
  const int n = static_cast<int>(x.size());
  ARCLOOP_THROW_UNLESS(options.max_exact_points >= 3, "speed-height fit: max_exact_points = ",
                       options.max_exact_points, " must be at least 3");
  // The starting line's points: all of them, or a fixed-seed sample (partial Fisher-Yates) when the
  // O(m^2) repeated median over all would take minutes (2 million rows: ~4e12 slopes).
  std::vector<int> start(n);
  for (int i = 0; i < n; ++i) start[i] = i;
  if (n > options.max_exact_points) {
    std::mt19937_64 rng(0x5eed);
    for (int k = 0; k < options.max_exact_points; ++k) {
      std::uniform_int_distribution<int> pick(k, n - 1);
      std::swap(start[k], start[pick(rng)]);
    }
    start.resize(options.max_exact_points);
  }
  // Siegel's repeated median: slope = med_i med_{j: x_j != x_i} slope(i, j).
  std::vector<double> inner, outer;
  for (int i : start) {
    inner.clear();
    for (int j : start) {
      if (std::abs(x[j] - x[i]) > 1e-12) inner.push_back((y[j] - y[i]) / (x[j] - x[i]));
    }
    if (!inner.empty()) outer.push_back(Median(inner));
  }
  ARCLOOP_THROW_UNLESS(!outer.empty(), "speed-height fit: needs at least two distinct speeds");
  double a = Median(outer);
  std::vector<double> icpt(n);
  for (int i = 0; i < n; ++i) icpt[i] = y[i] - a * x[i];
  double b = Median(icpt);

  std::vector<int> used;
  SpeedHeightFit fit;
  bool have_fit = false;
  std::vector<double> absr(n);
  for (int it = 1; it <= options.max_iterations; ++it) {
    for (int i = 0; i < n; ++i) absr[i] = std::abs(y[i] - (a * x[i] + b));
    const double scale = std::max(1.4826 * Median(absr), 1e-12);
    std::vector<int> next;
    for (int i = 0; i < n; ++i) {
      if (absr[i] <= options.outlier_threshold * scale) next.push_back(i);
    }
    if (have_fit && next == used) break;
    used = next;
    fit = Ols(x, y, used);
    fit.iterations = it;
    have_fit = true;
    a = fit.model.a();
    b = fit.model.b();
  }
  return fit;
}

}  // namespace arcloop
