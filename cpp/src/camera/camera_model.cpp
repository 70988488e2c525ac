// CameraModel: see arcloop/camera_model.h.
#include "arcloop/camera/camera_model.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include <cmath>
#include <vector>

#include "arcloop/util/throw.h"

namespace arcloop {

CameraModel::CameraModel(const CameraIntrinsics& intrinsics, const CameraDistortion& distortion, int width,
                         int height, const Eigen::Isometry3d& X_FC)
    : intrinsics_(intrinsics), distortion_(distortion), width_(width), height_(height), X_FC_(X_FC) {
  const auto& k = intrinsics;
  const auto& d = distortion;
  ARCLOOP_THROW_UNLESS(std::isfinite(k.fx) && std::isfinite(k.fy) && k.fx > 0 && k.fy > 0,
                       "camera intrinsics: expected fx, fy > 0 px, got fx=", k.fx, " fy=", k.fy);
  ARCLOOP_THROW_UNLESS(std::isfinite(k.cx) && std::isfinite(k.cy), "camera intrinsics: cx, cy must be finite");
  ARCLOOP_THROW_UNLESS(std::isfinite(d.k1) && std::isfinite(d.k2) && std::isfinite(d.p1) && std::isfinite(d.p2) &&
                           std::isfinite(d.k3),
                       "camera distortion: coefficients must be finite");
  ARCLOOP_THROW_UNLESS(width >= 1 && width <= 4096 && height >= 1 && height <= 4096,
                       "camera: expected width and height in 1..4096 px, got ", width, "x", height);
  ARCLOOP_THROW_UNLESS(X_FC.matrix().allFinite(), "camera hand-eye X_FC must be finite");
  const Eigen::Matrix3d R = X_FC.linear();
  ARCLOOP_THROW_UNLESS((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() < 1e-6 && R.determinant() > 0,
                       "camera hand-eye X_FC: rotation is not orthonormal");
}

Eigen::Vector2d CameraModel::Distort(const Eigen::Vector2d& xy) const {
  const auto& d = distortion_;
  const double x = xy.x(), y = xy.y();
  const double r2 = x * x + y * y;
  const double radial = 1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  const double xd = x * radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x);
  const double yd = y * radial + d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y;
  return {intrinsics_.fx * xd + intrinsics_.cx, intrinsics_.fy * yd + intrinsics_.cy};
}

namespace {
// Distortion residual and its Jacobian at normalised undistorted (x, y).
struct DistortionEval {
  double fx, fy, j11, j12, j21, j22, radial, radial_slope;
};

DistortionEval Evaluate(const CameraDistortion& d, double x, double y, double xd, double yd) {
  DistortionEval e;
  const double r2 = x * x + y * y;
  e.radial = 1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  const double dradial = d.k1 + r2 * (2 * d.k2 + 3 * d.k3 * r2);  // d radial / d r2
  e.fx = x * e.radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x) - xd;
  e.fy = y * e.radial + d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y - yd;
  e.j11 = e.radial + 2 * x * x * dradial + 2 * d.p1 * y + 6 * d.p2 * x;
  e.j12 = 2 * x * y * dradial + 2 * d.p1 * x + 2 * d.p2 * y;
  e.j21 = e.j12;
  e.j22 = e.radial + 2 * y * y * dradial + 6 * d.p1 * y + 2 * d.p2 * x;
  e.radial_slope = e.radial + 2 * r2 * dradial;  // d (r * radial) / d r
  return e;
}
}  // namespace

bool CameraModel::PixelToRay(const Eigen::Vector2d& uv, Eigen::Vector3d* ray_C) const {
  const auto& d = distortion_;
  // Target: distorted normalised coordinates.
  const double xd = (uv.x() - intrinsics_.cx) / intrinsics_.fx;
  const double yd = (uv.y() - intrinsics_.cy) / intrinsics_.fy;
  if (!std::isfinite(xd) || !std::isfinite(yd)) return false;
  double x = xd, y = yd;
  DistortionEval e = Evaluate(d, x, y, xd, yd);
  bool converged = false;
  // Damped Newton: halve the step while it does not reduce the residual.
  for (int it = 0; it < 50; ++it) {
    const double res = std::hypot(e.fx, e.fy);
    if (res < 1e-12) {
      converged = true;
      break;
    }
    const double det = e.j11 * e.j22 - e.j12 * e.j21;
    if (!(std::abs(det) > 1e-14)) return false;
    const double sx = (e.j22 * e.fx - e.j12 * e.fy) / det;
    const double sy = (-e.j21 * e.fx + e.j11 * e.fy) / det;
    double step = 1.0;
    bool improved = false;
    for (int h = 0; h < 30; ++h, step *= 0.5) {
      const DistortionEval trial = Evaluate(d, x - step * sx, y - step * sy, xd, yd);
      if (std::hypot(trial.fx, trial.fy) < res) {
        x -= step * sx;
        y -= step * sy;
        e = trial;
        improved = true;
        break;
      }
    }
    if (!improved) return false;  // stuck at a fold: the pixel is outside the model's valid field
  }
  if (!converged) return false;
  // The model must be one-to-one at the solution (radius increasing with radius), else the pixel
  // lies beyond the fold of an over-fitted polynomial.
  if (e.radial <= 0 || e.radial_slope <= 0) return false;
  *ray_C = Eigen::Vector3d(x, y, 1.0).normalized();
  return true;
}

Eigen::Vector3d CameraModel::PixelToRayOpenCV(const Eigen::Vector2d& uv) const {
  const cv::Matx33d K(intrinsics_.fx, 0, intrinsics_.cx, 0, intrinsics_.fy, intrinsics_.cy, 0, 0, 1);
  const std::vector<double> D{distortion_.k1, distortion_.k2, distortion_.p1, distortion_.p2, distortion_.k3};
  std::vector<cv::Point2d> src{cv::Point2d(uv.x(), uv.y())}, dst;
  cv::undistortPoints(src, dst, K, D, cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-14));
  return Eigen::Vector3d(dst[0].x, dst[0].y, 1.0).normalized();
}

bool CameraModel::Project(const Eigen::Vector3d& p_CP_C, Eigen::Vector2d* uv) const {
  if (!(p_CP_C.z() > 0)) return false;
  *uv = Distort(p_CP_C.head<2>() / p_CP_C.z());
  return true;
}

bool CameraModel::ProjectOpenCV(const Eigen::Isometry3d& X_WC, const Eigen::Vector3d& p_WP,
                                Eigen::Vector2d* uv) const {
  const Eigen::Isometry3d X_CW = X_WC.inverse();
  if (!((X_CW * p_WP).z() > 0)) return false;
  const Eigen::Matrix3d R_CW = X_CW.linear();
  cv::Matx33d R;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R(i, j) = R_CW(i, j);
  cv::Vec3d rvec;
  cv::Rodrigues(R, rvec);
  const cv::Vec3d tvec(X_CW.translation().x(), X_CW.translation().y(), X_CW.translation().z());
  const cv::Matx33d K(intrinsics_.fx, 0, intrinsics_.cx, 0, intrinsics_.fy, intrinsics_.cy, 0, 0, 1);
  const std::vector<double> D{distortion_.k1, distortion_.k2, distortion_.p1, distortion_.p2, distortion_.k3};
  std::vector<cv::Point3d> object{cv::Point3d(p_WP.x(), p_WP.y(), p_WP.z())};
  std::vector<cv::Point2d> image;
  cv::projectPoints(object, rvec, tvec, K, D, image);
  *uv = Eigen::Vector2d(image[0].x, image[0].y);
  return true;
}

}  // namespace arcloop
