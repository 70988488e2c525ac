#pragma once
// Frame letters and notation (X_AB, p_AB_C): docs/frames.md.
// HeightEstimator: one flame observation (a pixel at a time) -> the layer height there.
//
// Frames (Drake-style): W world (MA2010 base), T torch TCP (z_T = torch axis, pointing to the
// work), F MA1440 flange, C camera optical frame (X_WC = X_WF * X_FC, X_FC = the hand-eye
// transform held by the CameraModel), S positioner table TCP, P part frame (X_WP = X_WS * X_SP),
// M the flame point, R a point on the layer's rotation axis. Units: mm, rad, s.
//
// Method (docs/process.md, camera): the pixel is undistorted into a unit ray in C and carried into W; the
// flame point M is the point on the torch axis (through p_WTo along z_T) closest to that ray,
// and the distance between ray and axis there is the observation's quality. M goes into the
// part frame, is "flattened" by rotating it by -angle about the layer's rotation axis (through
// the point of rotation), and height = z of the flattened point - base_thickness - height_offset.
// With angle = 0 (flat layers) the height is the part-frame height above the base plate's top.
//
// Real time: Estimate() and EstimateAt() allocate nothing (joint workspaces are members, so one
// estimator per thread), take no lock and never throw; they report a status.
#include <Eigen/Core>
#include <Eigen/Geometry>

#include "arcloop/camera/camera_model.h"
#include "arcloop/dx200/joint_state_buffer.h"
#include "arcloop/kinematics/kinematics.h"

namespace arcloop {

/// The layer's rotation about the point of rotation, in the part frame P.
struct LayerFlattening {
  Eigen::Vector3d p_PR_P = Eigen::Vector3d::Zero();  ///< a point on the rotation axis (mm)
  Eigen::Vector3d axis_P = Eigen::Vector3d::UnitY();  ///< axis direction (unit; normalised on use)
  double angle = 0.0;                                  ///< the layer's rotation (rad); M is rotated by -angle
};

/// How a flame point M in the part frame P becomes a flattened height (mm above the table) for an
/// angled-layer part: the planner's convention (arcloop.plan.plan.Plan.flatten_height calls it).
/// LayerFlattening's rigid rotation gives the deviation from the layer's own plane instead, since
/// every layer plane of such a part passes through the rotation axis; the daemon uses this one. With d = p - axis point, r and phi
/// the polar radius and angle of d about the axis (phi from the part's x direction towards z),
/// height = base + r * phi * sin(theta) / theta; points below the axis plane keep their z.
struct PolarFlattening {
  Eigen::Vector3d p_PR_P = Eigen::Vector3d::Zero();  ///< a point R on the rotation axis (mm, in P)
  Eigen::Vector3d axis_P = Eigen::Vector3d::UnitY();  ///< axis direction (unit, in P)
  double theta = 0.0;                                  ///< layer angle (rad); 0: flat layers, height = z
  double base_thickness = 0.0;                         ///< base thickness (mm)
  /// Real time. The flattened height of the flame point p_PM_P (mm).
  double Height(const Eigen::Vector3d& p_PM_P) const;
};

struct HeightEstimatorOptions {
  double base_thickness = 4.0;         ///< base plate / base layer thickness (mm)
  double height_offset = 0.0;          ///< calibrated on the base layer (CalibrateHeightOffset) (mm)
  double max_ray_axis_distance = 2.0;  ///< larger -> kPoorQuality (mm)
  double min_ray_axis_angle = 0.05;    ///< ray and torch axis closer to parallel -> kDegenerate (rad)
  Eigen::Isometry3d X_SP = Eigen::Isometry3d::Identity();  ///< part frame on the positioner table (mm)

  /// Throws InvalidArgument naming the first option out of range.
  void Validate() const;
};

enum class HeightStatus {
  kOk,
  kPoorQuality,    ///< computed, but the ray misses the torch axis by more than max_ray_axis_distance
  kNoRay,          ///< pixel outside the camera model's valid field
  kDegenerate,     ///< ray (nearly) parallel to the torch axis, or the axis point behind the camera
  kNoJointState,   ///< EstimateAt: no joint state for the frame's time (see joint_status)
};
const char* ToString(HeightStatus status);

struct HeightObservation {
  HeightStatus status = HeightStatus::kNoRay;
  double height = 0.0;             ///< mm (valid for kOk and kPoorQuality)
  double ray_axis_distance = 0.0;  ///< mm: the quality figure
  double axis_offset = 0.0;        ///< M along the torch axis from the TCP (mm, + along z_T)
  Eigen::Vector3d p_WM = Eigen::Vector3d::Zero();       ///< flame point M in W (mm)
  Eigen::Vector3d p_PM_P = Eigen::Vector3d::Zero();     ///< flame point M in P (mm)
  Eigen::Vector3d p_flat_P = Eigen::Vector3d::Zero();   ///< after flattening, in P (mm)
  JointInterpolationStatus joint_status = JointInterpolationStatus::kOk;
};

/// Poses of the cell's frames for one joint state.
struct CellPoses {
  Eigen::Isometry3d X_WT;  ///< torch TCP
  Eigen::Isometry3d X_WC;  ///< camera
  Eigen::Isometry3d X_WP;  ///< part
};

class HeightEstimator {
 public:
  HeightEstimator(const HeightEstimator&) = default;
  HeightEstimator& operator=(const HeightEstimator&) = default;

  /// `model` must hold all three machines (throws InvalidArgument otherwise); options validated.
  HeightEstimator(const CellModel& model, const CameraModel& camera, const HeightEstimatorOptions& options = {});

  /// Real time. Geometry only: the observation from explicit poses (no kinematics involved).
  static HeightStatus Estimate(const CameraModel& camera, const HeightEstimatorOptions& options,
                               const Eigen::Vector2d& uv, const Eigen::Isometry3d& X_WT,
                               const Eigen::Isometry3d& X_WC, const Eigen::Isometry3d& X_WP,
                               const LayerFlattening& layer, HeightObservation* out);

  /// Real time. Poses of the torch, camera (hand-eye from the CameraModel) and part at joints q.
  CellPoses Poses(const CellJoints& q);

  /// Real time. The observation of pixel uv seen at time t (s): joints interpolated from `joints`.
  HeightStatus EstimateAt(const Eigen::Vector2d& uv, double t, const JointStateBuffer& joints,
                          const LayerFlattening& layer, HeightObservation* out, double max_gap = 0.1,
                          double max_hold = 0.0);

  /// Real time. The same from known joints.
  HeightStatus EstimateFromJoints(const Eigen::Vector2d& uv, const CellJoints& q, const LayerFlattening& layer,
                                  HeightObservation* out);

  const CameraModel& camera() const { return camera_; }
  const HeightEstimatorOptions& options() const { return options_; }
  /// Set after the base-layer calibration (mm).
  void set_height_offset(double offset_mm) { options_.height_offset = offset_mm; }

 private:
  CellModel model_;
  CameraModel camera_;
  HeightEstimatorOptions options_;
  Eigen::VectorXd q_robot_;   // 6, workspace
  Eigen::VectorXd q_station_; // 2, workspace
};

}  // namespace arcloop
