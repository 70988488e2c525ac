#pragma once
// Frame letters and notation (X_AB, p_AB_C): docs/frames.md.
// CameraModel: the IR camera's pinhole intrinsics and OpenCV lens distortion, and its mounting
// on the MA1440 flange (hand-eye transform).
//
// Frames: C = camera optical frame (origin at the projection centre, z along the optical axis,
// x to the right of the image, y down the image: OpenCV's convention); F = the MA1440 tool
// flange frame of the kinematics (kinematics.h), so X_WC = X_WF * X_FC.
// Units: pixels for intrinsics and image coordinates (pixel (row r, column c) has its centre at
// (u, v) = (c, r)), mm for positions, rad for angles. Distortion is OpenCV's
// (k1, k2, p1, p2, k3) plumb-bob model on normalised coordinates.
// Images are in the sensor's native orientation (the A320: 320 wide x 240 high); a frame source
// that delivers rotated frames rotates them back before tracking (camera.frame_rotation_deg).
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace arcloop {

struct CameraIntrinsics {
  double fx = 0.0;  ///< focal length along u (px)
  double fy = 0.0;  ///< focal length along v (px)
  double cx = 0.0;  ///< principal point u (px)
  double cy = 0.0;  ///< principal point v (px)
};

/// OpenCV's distortion coefficients (k1, k2, p1, p2, k3); all zero = an ideal pinhole.
struct CameraDistortion {
  double k1 = 0.0, k2 = 0.0, p1 = 0.0, p2 = 0.0, k3 = 0.0;
};

class CameraModel {
 public:
  /// Copyable and movable (plain values).
  CameraModel(const CameraModel&) = default;
  CameraModel& operator=(const CameraModel&) = default;

  /// Throws InvalidArgument unless fx, fy > 0, width, height in 1..4096 and all values finite.
  /// X_FC: camera frame C in the MA1440 flange frame F (mm).
  CameraModel(const CameraIntrinsics& intrinsics, const CameraDistortion& distortion, int width, int height,
              const Eigen::Isometry3d& X_FC = Eigen::Isometry3d::Identity());

  const CameraIntrinsics& intrinsics() const { return intrinsics_; }
  const CameraDistortion& distortion() const { return distortion_; }
  int width() const { return width_; }
  int height() const { return height_; }
  const Eigen::Isometry3d& X_FC() const { return X_FC_; }

  /// Real time (no allocation): observed (distorted) pixel -> unit ray in C. Newton iteration on
  /// the distortion model to |residual| < 1e-12 (normalised); returns false (and leaves *ray_C
  /// untouched) if it does not converge, e.g. far outside the calibrated field.
  bool PixelToRay(const Eigen::Vector2d& uv, Eigen::Vector3d* ray_C) const;

  /// The same through cv::undistortPoints (allocates; reference for tests, not the frame path).
  Eigen::Vector3d PixelToRayOpenCV(const Eigen::Vector2d& uv) const;

  /// Real time: point p_CP_C (mm, z > 0) -> distorted pixel. False if z <= 0.
  bool Project(const Eigen::Vector3d& p_CP_C, Eigen::Vector2d* uv) const;

  /// The same through cv::projectPoints for a point in world W seen from a camera at X_WC
  /// (allocates; for rendering and tests). False if the point is behind the camera.
  bool ProjectOpenCV(const Eigen::Isometry3d& X_WC, const Eigen::Vector3d& p_WP, Eigen::Vector2d* uv) const;

  /// Normalised undistorted coordinates (x/z, y/z) -> distorted pixel (the forward model).
  Eigen::Vector2d Distort(const Eigen::Vector2d& xy) const;

 private:
  CameraIntrinsics intrinsics_;
  CameraDistortion distortion_;
  int width_ = 0;
  int height_ = 0;
  Eigen::Isometry3d X_FC_ = Eigen::Isometry3d::Identity();
};

}  // namespace arcloop
