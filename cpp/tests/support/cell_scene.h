#pragma once
// Test support: a known flame point on a known layer, placed in the real cell (urdf/cell.urdf) by the
// kinematics: the positioner tilts the part, the MA2010 holds the torch 3 mm above the flame point,
// the MA1440 holds the A320 camera 500 mm away looking 15 deg down. Frames: docs/frames.md (M the
// flame point). Units: mm, rad. Not for production code.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "arcloop/camera/camera_model.h"
#include "arcloop/dx200/joint_state_buffer.h"
#include "arcloop/height/height_estimator.h"
#include "arcloop/kinematics/kinematics.h"

namespace arcloop::testing {

/// The hand-eye of config/cell.yaml (and the URDF's placeholder): C 80 mm out of the flange,
/// x_C = -y_F, y_C = x_F, z_C = z_F.
inline Eigen::Isometry3d HandEye() {
  Eigen::Isometry3d X_FC = Eigen::Isometry3d::Identity();
  Eigen::Matrix3d R_FC;
  R_FC << 0, 1, 0, -1, 0, 0, 0, 0, 1;
  X_FC.linear() = R_FC;
  X_FC.translation() = Eigen::Vector3d(0, 0, 80);
  return X_FC;
}

/// The lab's FLIR A320 calibration (distorted) on that hand-eye.
inline CameraModel A320() {
  return CameraModel(CameraIntrinsics{749.40, 751.47, 159.93, 146.52},
                     CameraDistortion{-0.666, 21.50, 0.0124, 4.6e-5, -284.7}, 320, 240, HandEye());
}

inline Eigen::Matrix3d RotY(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()).toRotationMatrix(); }

/// Layer 20 of the bent tube, theta = 0.42743 deg per layer about an axis along y_P through the point
/// of rotation R (x = -224.189 mm, on the base top at z = 4 mm); X_SP = identity.
struct CellScene {
  CellModel model = CellModel::FromUrdfFile(std::string(ARCLOOP_SOURCE_DIR) + "/urdf/cell.urdf");
  LayerFlattening layer;
  double true_height = 0.0;  // of the flame point, rigidly flattened (LayerFlattening), above the base top
  Eigen::Vector3d p_PM_P;    // the flame point M in the part frame
  CellJoints q;              // the cell's joints for it
  Eigen::Isometry3d X_WT, X_WC, X_WP;

  CellScene() {
    layer.p_PR_P = Eigen::Vector3d(-224.189, 0, 4.0);
    layer.axis_P = Eigen::Vector3d::UnitY();
    layer.angle = 20 * 0.42743 * M_PI / 180;
    // The flame on the tube's circle (radius 25 mm) at 36 mm above the base top, flattened.
    const Eigen::Vector3d p_flat(25 * std::cos(0.9), 25 * std::sin(0.9), 4.0 + 36.0);
    true_height = 36.0;
    // Unflatten by hand (rotation by +angle about y through R): x' = c dx + s dz, z' = -s dx + c dz.
    const double c = std::cos(layer.angle), s = std::sin(layer.angle);
    const Eigen::Vector3d d = p_flat - layer.p_PR_P;
    p_PM_P = layer.p_PR_P + Eigen::Vector3d(c * d.x() + s * d.z(), d.y(), -s * d.x() + c * d.z());

    // Positioner: tilt the part so the layer's normal points up (the closed-form positioner IK).
    const Eigen::Vector3d n_P = RotY(layer.angle) * Eigen::Vector3d::UnitZ();
    IkResult pos = PositionerIk(model, n_P, Eigen::Vector2d(0, 0.7));
    EXPECT_TRUE(pos.ok()) << IkStatusName(pos.info.status);
    q.segment<2>(12) = pos.q;
    X_WP = ForwardKinematics(model, Machine::kD500B, pos.q, ToolFrame::kTool);
    const Eigen::Vector3d p_WM = X_WP * p_PM_P;

    // Torch: 10 deg push angle about y, TCP 3 mm above the flame point along the torch axis.
    Eigen::Isometry3d X_WT_target = Eigen::Isometry3d::Identity();
    X_WT_target.linear() = RotY(M_PI + 10 * M_PI / 180);  // z_T points down, tilted
    X_WT_target.translation() = p_WM - 3.0 * X_WT_target.linear().col(2);
    Eigen::VectorXd seed(6);
    seed << -0.5, 0.5, 0.0, 0.0, -0.8, 0.0;
    IkResult torch = InverseKinematics(model, Machine::kMA2010, X_WT_target, seed);
    EXPECT_TRUE(torch.ok()) << IkStatusName(torch.info.status) << " " << torch.info.position_error_mm;
    q.segment<6>(0) = torch.q;
    X_WT = ForwardKinematics(model, Machine::kMA2010, torch.q, ToolFrame::kTool);

    // Camera: 500 mm from the flame on the MA1440's side, looking 15 deg down at it.
    const Eigen::Vector3d p_WB1440 = model.X_WB(Machine::kMA1440).translation();
    Eigen::Vector3d h = p_WM - p_WB1440;
    h.z() = 0;
    h.normalize();  // horizontal, from the camera robot towards the flame
    const double down = 15 * M_PI / 180;
    Eigen::Vector3d view = std::cos(down) * h - std::sin(down) * Eigen::Vector3d::UnitZ();
    // Aim 20 mm above and 60 mm beside the flame, so it sits ~95 px off the principal point,
    // where the lens distortion moves it by more than half a pixel.
    const Eigen::Vector3d side = h.cross(Eigen::Vector3d::UnitZ());
    const Eigen::Vector3d p_W_aim = p_WM + 20.0 * Eigen::Vector3d::UnitZ() + 60.0 * side;
    const Eigen::Vector3d p_W_cam = p_WM - 500.0 * view;
    view = (p_W_aim - p_W_cam).normalized();
    Eigen::Vector3d y_C = -Eigen::Vector3d::UnitZ() - (-Eigen::Vector3d::UnitZ()).dot(view) * view;
    y_C.normalize();
    Eigen::Isometry3d X_WC_target = Eigen::Isometry3d::Identity();
    X_WC_target.linear() << y_C.cross(view), y_C, view;
    X_WC_target.translation() = p_W_cam;
    const Eigen::Isometry3d X_WF_target = X_WC_target * HandEye().inverse();
    Eigen::VectorXd seed2(6);
    seed2 << 0.0, 0.3, -0.2, 0.0, -0.5, 0.0;
    IkResult cam = InverseKinematics(model, Machine::kMA1440, X_WF_target, seed2, {}, ToolFrame::kFlange);
    EXPECT_TRUE(cam.ok()) << IkStatusName(cam.info.status) << " " << cam.info.position_error_mm;
    q.segment<6>(6) = cam.q;
    X_WC = ForwardKinematics(model, Machine::kMA1440, cam.q, ToolFrame::kFlange) * HandEye();
  }

  /// The flame point M in the world (mm).
  Eigen::Vector3d p_WM() const { return X_WP * p_PM_P; }
};

}  // namespace arcloop::testing
