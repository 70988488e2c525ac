// CameraModel against OpenCV's projectPoints / undistortPoints with the A320 calibration.
#include "arcloop/camera/camera_model.h"

#include <gtest/gtest.h>

#include <cmath>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

// The lab's OpenCV calibration of the A320 (docs/process.md, camera).
CameraModel A320() {
  return CameraModel(CameraIntrinsics{749.40, 751.47, 159.93, 146.52},
                     CameraDistortion{-0.666, 21.50, 0.0124, 4.6e-5, -284.7}, 320, 240);
}

TEST(CameraModel, ProjectMatchesOpenCV) {
  const CameraModel cam = A320();
  Eigen::Isometry3d X_WC = Eigen::Isometry3d::Identity();
  X_WC.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  X_WC.translation() = Eigen::Vector3d(100, -50, 20);
  int n = 0;
  for (double x = -0.2; x <= 0.2; x += 0.05) {
    for (double y = -0.15; y <= 0.15; y += 0.05) {
      const Eigen::Vector3d p_CP_C = 500.0 * Eigen::Vector3d(x, y, 1.0);
      const Eigen::Vector3d p_WP = X_WC * p_CP_C;
      Eigen::Vector2d a, b;
      ASSERT_TRUE(cam.Project(p_CP_C, &a));
      ASSERT_TRUE(cam.ProjectOpenCV(X_WC, p_WP, &b));
      EXPECT_LT((a - b).norm(), 1e-6) << x << "," << y;
      ++n;
    }
  }
  EXPECT_GT(n, 50);
  Eigen::Vector2d uv;
  EXPECT_FALSE(cam.Project(Eigen::Vector3d(0, 0, -1), &uv));
  EXPECT_FALSE(cam.ProjectOpenCV(X_WC, X_WC * Eigen::Vector3d(0, 0, -1), &uv));
}

// Distorted normalised radius of a pixel.
double DistortedRadius(const CameraModel& cam, double u, double v) {
  return std::hypot((u - cam.intrinsics().cx) / cam.intrinsics().fx, (v - cam.intrinsics().cy) / cam.intrinsics().fy);
}

TEST(CameraModel, PixelToRayInvertsProjectionOverTheImage) {
  // The lab's calibration (k2 = 21.5, k3 = -284.7) is an over-fitted polynomial: r * radial(r) peaks
  // at r = 0.3114, distorted radius 0.2734 (~205 px), so the image corners (0.289) lie beyond the
  // fold, where no undistorted ray maps to them. Inside it the inverse is exact.
  const CameraModel cam = A320();
  double worst = 0;
  int inside = 0, outside = 0;
  for (double u = 0; u <= 320; u += 10) {
    for (double v = 0; v <= 240; v += 10) {
      const double rd = DistortedRadius(cam, u, v);
      Eigen::Vector3d ray;
      if (rd > 0.2734) {
        EXPECT_FALSE(cam.PixelToRay(Eigen::Vector2d(u, v), &ray)) << u << "," << v;
        ++outside;
        continue;
      }
      if (rd > 0.265) continue;  // next to the fold the inverse is ill-conditioned
      ++inside;
      ASSERT_TRUE(cam.PixelToRay(Eigen::Vector2d(u, v), &ray)) << u << "," << v;
      EXPECT_NEAR(ray.norm(), 1.0, 1e-12);
      Eigen::Vector2d back;
      ASSERT_TRUE(cam.Project(ray * 480.0, &back));
      worst = std::max(worst, (back - Eigen::Vector2d(u, v)).norm());
      // OpenCV's undistortPoints (fixed-point iteration) agrees where it converges (rd < 0.2).
      if (rd < 0.2) {
        const Eigen::Vector3d ref = cam.PixelToRayOpenCV(Eigen::Vector2d(u, v));
        EXPECT_LT(std::acos(std::min(1.0, ray.dot(ref))), 1e-7) << u << "," << v;
      }
    }
  }
  EXPECT_LT(worst, 1e-8);
  EXPECT_GT(inside, 700);
  EXPECT_GE(outside, 4);  // at least the corners
  // The principal point looks along the optical axis.
  Eigen::Vector3d ray;
  ASSERT_TRUE(cam.PixelToRay(Eigen::Vector2d(159.93, 146.52), &ray));
  EXPECT_LT((ray - Eigen::Vector3d::UnitZ()).norm(), 1e-12);
}

TEST(CameraModel, DistortionMattersAtTheEdge) {
  // Without undistortion (the lab's live service) a ray near the edge is off by pixels.
  const CameraModel cam = A320();
  const CameraModel pinhole(cam.intrinsics(), CameraDistortion{}, 320, 240);
  Eigen::Vector3d a, b;
  ASSERT_TRUE(cam.PixelToRay(Eigen::Vector2d(20, 60), &a));
  ASSERT_TRUE(pinhole.PixelToRay(Eigen::Vector2d(20, 60), &b));
  EXPECT_GT(std::acos(a.dot(b)) * cam.intrinsics().fx, 0.5);  // > 0.5 px equivalent
}

TEST(CameraModel, RejectsBadParameters) {
  EXPECT_THROW(CameraModel(CameraIntrinsics{0, 1, 0, 0}, {}, 320, 240), InvalidArgument);
  EXPECT_THROW(CameraModel(CameraIntrinsics{1, 1, 0, 0}, {}, 0, 240), InvalidArgument);
  EXPECT_THROW(CameraModel(CameraIntrinsics{1, 1, 0, 0}, CameraDistortion{NAN, 0, 0, 0, 0}, 320, 240),
               InvalidArgument);
  Eigen::Isometry3d bad = Eigen::Isometry3d::Identity();
  bad.linear()(0, 0) = 2;
  EXPECT_THROW(CameraModel(CameraIntrinsics{1, 1, 0, 0}, {}, 320, 240, bad), InvalidArgument);
}

}  // namespace
}  // namespace arcloop
