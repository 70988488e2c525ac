#include "arcloop/camera/twin_arc_scene.h"

#include <algorithm>
#include <cmath>

namespace arcloop {

TwinArcScene::TwinArcScene(const CellModel& model, const Eigen::Isometry3d& X_SP, const PolarFlattening& flattening)
    : model_(model), X_SP_(X_SP), flattening_(flattening) {}

bool TwinArcScene::SurfaceUnder(const TwinSurfaceView& s, int seg, const Eigen::Vector3d& p, double* h) {
  if (s.heights == nullptr || s.chord_P == nullptr || s.n_segments < 1 || s.samples < 1 || seg < 0 ||
      seg >= s.n_segments)
    return false;
  const Eigen::Map<const Eigen::Vector3d> a(s.chord_P + 3 * seg);
  const Eigen::Vector3d ab = Eigen::Map<const Eigen::Vector3d>(s.chord_P + 3 * (seg + 1)) - a;
  const double den = ab.dot(ab);
  const double frac = den > 0.0 ? std::clamp((p - a).dot(ab) / den, 0.0, 1.0) : 0.5;
  const long size = static_cast<long>(s.n_segments) * s.samples;
  double x = seg * s.samples + frac * s.samples - 0.5;   // sample j of the segment sits at (j + 0.5) / samples
  if (!s.closed) x = std::clamp(x, 0.0, static_cast<double>(size - 1));
  const double fl = std::floor(x);
  const long i0 = static_cast<long>(fl);
  const double w = x - fl;
  const auto wrap = [size](long i) { return static_cast<std::size_t>(((i % size) + size) % size); };
  *h = (1.0 - w) * s.heights[wrap(i0)] + w * s.heights[wrap(i0 + 1)];
  return true;
}

TwinArcPoint TwinArcScene::Compute(const Eigen::VectorXd& q_robot, const Eigen::VectorXd& q_station,
                                   const Eigen::VectorXd& q_camera, const Eigen::Isometry3d& X_FC, bool arc,
                                   double above, int segment, const TwinSurfaceView* surface, double fallback_height,
                                   bool mirror) const {
  TwinArcPoint out;
  if (q_robot.size() != model_.num_joints(Machine::kMA2010) || q_station.size() != model_.num_joints(Machine::kD500B) ||
      q_camera.size() != model_.num_joints(Machine::kMA1440)) {
    out.p_C.setConstant(std::nan(""));
    return out;
  }
  const Eigen::Isometry3d X_WT = ForwardKinematics(model_, Machine::kMA2010, q_robot, ToolFrame::kTool);
  const Eigen::Isometry3d X_WC = ForwardKinematics(model_, Machine::kMA1440, q_camera, ToolFrame::kFlange) * X_FC;
  const Eigen::Isometry3d X_CW = X_WC.inverse(Eigen::Isometry);
  const Eigen::Vector3d p_T = X_WT.translation();
  Eigen::Vector3d p_W = p_T;
  if (arc) {
    const Eigen::Isometry3d X_WP = ForwardKinematics(model_, Machine::kD500B, q_station, ToolFrame::kTool) * X_SP_;
    const Eigen::Isometry3d X_PW = X_WP.inverse(Eigen::Isometry);
    const Eigen::Vector3d z_T = X_WT.linear().col(2);
    double h = fallback_height;
    if (surface != nullptr) {
      double under = 0.0;
      if (SurfaceUnder(*surface, segment, X_PW * p_T, &under)) h = under;
    }
    const double target = h + above;
    // Newton on the axis for the point whose flattened height is the target; the derivative by central
    // differences (the reference's steps and stopping rules, so both find the same point)
    double s = 0.0, d = -1.0;
    const auto height_at = [&](double si) { return flattening_.Height(X_PW * (p_T + si * z_T)); };
    for (int it = 0; it < 8; ++it) {
      const double r = height_at(s) - target;
      if (std::abs(r) < 1e-6) break;
      d = ((height_at(s + 1e-3) - target) - (height_at(s - 1e-3) - target)) / 2e-3;
      if (std::abs(d) < 1e-9) break;
      s -= r / d;
    }
    p_W = p_T + s * z_T;
    if (mirror && std::abs(d) > 1e-9) {
      out.has_mirror = true;
      out.p_C_mirror = X_CW * (p_W - (2.0 * above / d) * z_T);
    }
  }
  out.p_C = X_CW * p_W;
  return out;
}

}  // namespace arcloop
