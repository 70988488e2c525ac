// HeightEstimator: see arcloop/height/height_estimator.h (frames: docs/frames.md).
#include "arcloop/height/height_estimator.h"

#include <cmath>

#include "arcloop/util/throw.h"

namespace arcloop {

const char* ToString(HeightStatus status) {
  switch (status) {
    case HeightStatus::kOk: return "ok";
    case HeightStatus::kPoorQuality: return "poor_quality";
    case HeightStatus::kNoRay: return "no_ray";
    case HeightStatus::kDegenerate: return "degenerate";
    case HeightStatus::kNoJointState: return "no_joint_state";
  }
  return "?";
}

void HeightEstimatorOptions::Validate() const {
  ARCLOOP_THROW_UNLESS(std::isfinite(base_thickness), "base_thickness must be finite (mm)");
  ARCLOOP_THROW_UNLESS(std::isfinite(height_offset), "height_offset must be finite (mm)");
  ARCLOOP_THROW_UNLESS(max_ray_axis_distance > 0, "max_ray_axis_distance: expected > 0 mm, got ",
                       max_ray_axis_distance);
  ARCLOOP_THROW_UNLESS(min_ray_axis_angle >= 0 && min_ray_axis_angle < 1.5,
                       "min_ray_axis_angle: expected 0..1.5 rad, got ", min_ray_axis_angle);
  ARCLOOP_THROW_UNLESS(X_SP.matrix().allFinite(), "X_SP must be finite");
}

HeightEstimator::HeightEstimator(const CellModel& model, const CameraModel& camera,
                                 const HeightEstimatorOptions& options)
    : model_(model), camera_(camera), options_(options), q_robot_(6), q_station_(2) {
  options_.Validate();
  ARCLOOP_THROW_UNLESS(model.has(Machine::kMA2010) && model.has(Machine::kMA1440) && model.has(Machine::kD500B),
                       "height estimator: the cell model '", model.source(),
                       "' must hold the MA2010, the MA1440 and the D500B");
  ARCLOOP_THROW_UNLESS(model.num_joints(Machine::kMA2010) == 6 && model.num_joints(Machine::kMA1440) == 6 &&
                           model.num_joints(Machine::kD500B) == 2,
                       "height estimator: expected 6 + 6 + 2 joints in the cell model");
}

HeightStatus HeightEstimator::Estimate(const CameraModel& camera, const HeightEstimatorOptions& options,
                                       const Eigen::Vector2d& uv, const Eigen::Isometry3d& X_WT,
                                       const Eigen::Isometry3d& X_WC, const Eigen::Isometry3d& X_WP,
                                       const LayerFlattening& layer, HeightObservation* out) {
  Eigen::Vector3d ray_C;
  if (!camera.PixelToRay(uv, &ray_C)) {
    out->status = HeightStatus::kNoRay;
    return out->status;
  }
  // Torch axis: p_WTo + s z_T; camera ray: p_WCo + r d_W (|z_T| = |d_W| = 1).
  const Eigen::Vector3d z_T = X_WT.linear().col(2);
  const Eigen::Vector3d d_W = X_WC.linear() * ray_C;
  const Eigen::Vector3d w0 = X_WT.translation() - X_WC.translation();
  const double b = z_T.dot(d_W);
  const double denom = 1.0 - b * b;  // sin^2 of the angle between them
  if (!(denom > std::pow(std::sin(options.min_ray_axis_angle), 2)) || denom <= 1e-12) {
    out->status = HeightStatus::kDegenerate;
    return out->status;
  }
  const double dd = z_T.dot(w0), e = d_W.dot(w0);
  const double s = (b * e - dd) / denom;  // along the torch axis
  const double r = (e - b * dd) / denom;  // along the ray
  if (!(r > 0)) {
    out->status = HeightStatus::kDegenerate;
    return out->status;
  }
  const Eigen::Vector3d p_WM = X_WT.translation() + s * z_T;  // the flame point M
  const Eigen::Vector3d p_WG = X_WC.translation() + r * d_W;  // G: the ray's point nearest the axis
  out->p_WM = p_WM;
  out->axis_offset = s;
  out->ray_axis_distance = (p_WM - p_WG).norm();
  out->p_PM_P = X_WP.inverse() * p_WM;
  const Eigen::Vector3d axis = layer.axis_P.normalized();
  const Eigen::AngleAxisd unrotate(-layer.angle, axis);
  out->p_flat_P = unrotate * (out->p_PM_P - layer.p_PR_P) + layer.p_PR_P;
  out->height = out->p_flat_P.z() - options.base_thickness - options.height_offset;
  out->status = out->ray_axis_distance <= options.max_ray_axis_distance ? HeightStatus::kOk
                                                                         : HeightStatus::kPoorQuality;
  return out->status;
}

CellPoses HeightEstimator::Poses(const CellJoints& q) {
  CellPoses p;
  q_robot_ = q.segment<6>(0);
  p.X_WT = ForwardKinematics(model_, Machine::kMA2010, q_robot_, ToolFrame::kTool);
  q_robot_ = q.segment<6>(6);
  p.X_WC = ForwardKinematics(model_, Machine::kMA1440, q_robot_, ToolFrame::kFlange) * camera_.X_FC();
  q_station_ = q.segment<2>(12);
  p.X_WP = ForwardKinematics(model_, Machine::kD500B, q_station_, ToolFrame::kTool) * options_.X_SP;
  return p;
}

HeightStatus HeightEstimator::EstimateFromJoints(const Eigen::Vector2d& uv, const CellJoints& q,
                                                 const LayerFlattening& layer, HeightObservation* out) {
  const CellPoses p = Poses(q);
  out->joint_status = JointInterpolationStatus::kOk;
  return Estimate(camera_, options_, uv, p.X_WT, p.X_WC, p.X_WP, layer, out);
}

HeightStatus HeightEstimator::EstimateAt(const Eigen::Vector2d& uv, double t, const JointStateBuffer& joints,
                                         const LayerFlattening& layer, HeightObservation* out, double max_gap,
                                         double max_hold) {
  CellJoints q;
  out->joint_status = joints.Interpolate(t, &q, max_gap, max_hold);
  if (out->joint_status != JointInterpolationStatus::kOk) {
    out->status = HeightStatus::kNoJointState;
    return out->status;
  }
  const CellPoses p = Poses(q);
  return Estimate(camera_, options_, uv, p.X_WT, p.X_WC, p.X_WP, layer, out);
}

double PolarFlattening::Height(const Eigen::Vector3d& p_PM_P) const {
  // Polar coordinates in the plane normal to the axis, from the part's x towards its z (the
  // planner's convention, whatever the axis' sign).
  const Eigen::Vector3d u = axis_P.normalized();
  Eigen::Vector3d ex = Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitX().dot(u) * u;
  Eigen::Vector3d ez = Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitZ().dot(u) * u;
  if (ex.norm() < 1e-9 || ez.norm() < 1e-9) return p_PM_P.z();  // axis along x or z: not an angled part
  ex.normalize();
  ez.normalize();
  const Eigen::Vector3d d = p_PM_P - p_PR_P;
  const double x = d.dot(ex), z = d.dot(ez);
  if (theta == 0.0 || z < 0.0) return p_PM_P.z();
  const double r = std::hypot(x, z), phi = std::atan2(z, x);
  return base_thickness + r * phi * (std::sin(theta) / theta);
}

}  // namespace arcloop
