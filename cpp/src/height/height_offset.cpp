#include "arcloop/height/height_offset.h"

#include <cmath>
#include <vector>

#include "arcloop/util/median.h"
#include "arcloop/util/throw.h"

namespace arcloop {

HeightOffsetCalibration CalibrateHeightOffset(const Eigen::VectorXd& measured_mm, const Eigen::VectorXd& planned_mm,
                                              int min_segments) {
  ARCLOOP_THROW_UNLESS(measured_mm.size() == planned_mm.size(), "height offset calibration: ", measured_mm.size(),
                       " measured and ", planned_mm.size(), " planned heights (expected one of each per segment)");
  ARCLOOP_THROW_UNLESS(min_segments >= 1, "min_segments: expected >= 1, got ", min_segments);
  std::vector<double> d;
  d.reserve(static_cast<std::size_t>(measured_mm.size()));
  for (Eigen::Index k = 0; k < measured_mm.size(); ++k)
    if (std::isfinite(measured_mm[k]) && std::isfinite(planned_mm[k])) d.push_back(measured_mm[k] - planned_mm[k]);
  HeightOffsetCalibration c;
  c.segments = static_cast<int>(d.size());
  if (c.segments < min_segments) return c;
  c.ok = true;
  c.offset_mm = Median(&d);
  for (double& x : d) x = std::abs(x - c.offset_mm);
  c.spread_mm = kMadToSigma * Median(&d);
  return c;
}

}  // namespace arcloop
