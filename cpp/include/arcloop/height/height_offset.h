#pragma once
// Frame letters and notation (heights in the part frame P): docs/frames.md.
// The height-offset calibration, once per build, on the base layer: the bias of the whole
// measurement chain (camera model, hand-eye, where the arc is brightest) is the median over the
// base layer's segments of (measured - planned) height; the daemon subtracts it from every later
// height (the layer spec's "height_offset_mm", HeightEstimatorOptions::height_offset).
// Heights are flattened heights above the table (mm, height_estimator.h); NaN = no reading.
// Not real time (allocates).
#include <Eigen/Core>

namespace arcloop {

struct HeightOffsetCalibration {
  bool ok = false;         ///< false: fewer than min_segments segments have both heights (offset_mm 0)
  double offset_mm = 0.0;  ///< median over those segments of (measured - planned) (mm); subtract it
  double spread_mm = 0.0;  ///< robust spread of the per-segment differences, 1.4826 * MAD (mm)
  int segments = 0;        ///< segments with a finite measured and planned height
};

/// The offset from per-segment measured and planned heights (mm, same length; NaN or inf =
/// missing). Never fails for missing data: ok = false says there were too few readings.
/// Throws InvalidArgument when the lengths differ or min_segments < 1.
HeightOffsetCalibration CalibrateHeightOffset(const Eigen::VectorXd& measured_mm, const Eigen::VectorXd& planned_mm,
                                              int min_segments = 3);

}  // namespace arcloop
