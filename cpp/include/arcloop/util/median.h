#pragma once
// The median and the MAD-to-sigma factor, shared by the segment aggregation and the height-offset
// calibration so both use numpy.median's rule.
#include <algorithm>
#include <vector>

namespace arcloop {

/// 1.4826 * MAD estimates the standard deviation of Gaussian data.
inline constexpr double kMadToSigma = 1.4826;

/// Median of *v: the middle value, or the mean of the two middle values for an even count
/// (numpy.median). Reorders *v; v must not be empty. Real time: no allocation, O(n).
inline double Median(std::vector<double>* v) {
  const auto n = v->size();
  const auto mid = v->begin() + static_cast<std::ptrdiff_t>(n / 2);
  std::nth_element(v->begin(), mid, v->end());
  const double hi = *mid;
  if (n % 2 == 1) return hi;
  const double lo = *std::max_element(v->begin(), mid);
  return 0.5 * (lo + hi);
}

}  // namespace arcloop
