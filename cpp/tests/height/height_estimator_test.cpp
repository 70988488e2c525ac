// HeightEstimator: a known flame point on a known layer, seen through the real cell kinematics
// (urdf/cell.urdf) and the A320 camera model; the frame is rendered, tracked, and turned back
// into a height.
#include "arcloop/height/height_estimator.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "arcloop/flame/flame_tracker.h"
#include "arcloop/util/throw.h"
#include "../support/cell_scene.h"
#include "../support/render.h"

namespace arcloop {
namespace {

using testing::A320;
using testing::HandEye;
using testing::RotY;
using Scene = testing::CellScene;

TEST(HeightEstimator, ExactPixelGivesTheTrueHeight) {
  Scene s;
  HeightEstimator est(s.model, A320());
  const Eigen::Vector3d p_WM = s.X_WP * s.p_PM_P;
  Eigen::Vector2d uv;
  ASSERT_TRUE(A320().Project(s.X_WC.inverse() * p_WM, &uv));
  std::printf("camera pose check: distance %.1f mm, flame at pixel (%.2f, %.2f), joints MA1440 %s\n",
              (s.X_WC.translation() - p_WM).norm(), uv.x(), uv.y(),
              [&] {
                static char buf[200];
                std::snprintf(buf, sizeof buf, "%.3f %.3f %.3f %.3f %.3f %.3f", s.q[6], s.q[7], s.q[8], s.q[9],
                              s.q[10], s.q[11]);
                return buf;
              }());
  EXPECT_NEAR((s.X_WC.translation() - p_WM).norm(), 500.0, 1e-3);
  // Off-centre, where the distortion moves the pixel: without it the pixel would differ.
  EXPECT_GT((uv - Eigen::Vector2d(159.93, 146.52)).norm(), 80.0);
  Eigen::Vector2d pinhole_uv;
  CameraModel pinhole(A320().intrinsics(), CameraDistortion{}, 320, 240, HandEye());
  ASSERT_TRUE(pinhole.Project(s.X_WC.inverse() * p_WM, &pinhole_uv));
  EXPECT_GT((uv - pinhole_uv).norm(), 0.3);
  HeightObservation obs;
  ASSERT_EQ(est.EstimateFromJoints(uv, s.q, s.layer, &obs), HeightStatus::kOk);
  EXPECT_NEAR(obs.height, s.true_height, 1e-4);
  EXPECT_LT(obs.ray_axis_distance, 1e-4);
  EXPECT_NEAR(obs.axis_offset, 3.0, 1e-4);
  EXPECT_LT((obs.p_PM_P - s.p_PM_P).norm(), 1e-4);
  // The static, pose-only path gives the same.
  HeightObservation direct;
  ASSERT_EQ(HeightEstimator::Estimate(A320(), {}, uv, s.X_WT, s.X_WC, s.X_WP, s.layer, &direct), HeightStatus::kOk);
  EXPECT_NEAR(direct.height, obs.height, 1e-9);
  // Calibrated offset and base thickness subtract.
  est.set_height_offset(0.25);
  ASSERT_EQ(est.EstimateFromJoints(uv, s.q, s.layer, &obs), HeightStatus::kOk);
  EXPECT_NEAR(obs.height, s.true_height - 0.25, 1e-4);
}

TEST(HeightEstimator, RenderedTrackedFrameGivesTheHeightWithinATenthOfAMillimetre) {
  Scene s;
  const CameraModel cam = A320();
  HeightEstimator est(s.model, cam);
  const Eigen::Vector3d p_WM = s.X_WP * s.p_PM_P;
  Eigen::Vector2d uv;
  ASSERT_TRUE(cam.ProjectOpenCV(s.X_WC, p_WM, &uv));  // the renderer's projection
  for (auto centroid : {FlameCentroid::kBinary, FlameCentroid::kIntensityWeighted}) {
    for (double du : {0.0, 0.31, -0.27}) {
      testing::FlameScene scene;
      scene.u = uv.x() + du;  // a family of sub-pixel positions (the flame point moves along the axis)
      scene.v = uv.y() + 0.43 * du;
      scene.peak = 50000;
      FlameTrackerOptions o;
      o.centroid = centroid;
      FlameTracker tracker(o);
      FlameDetection d;
      ASSERT_EQ(tracker.Detect(testing::Render(scene), &d), FlameStatus::kDetected);
      HeightObservation truth, obs;
      ASSERT_EQ(est.EstimateFromJoints(Eigen::Vector2d(scene.u, scene.v), s.q, s.layer, &truth), HeightStatus::kOk);
      ASSERT_NE(est.EstimateFromJoints(d.uv(), s.q, s.layer, &obs), HeightStatus::kNoRay);
      EXPECT_NEAR(obs.height, truth.height, 0.1) << ToString(centroid) << " du " << du;
      if (du == 0.0) {
        EXPECT_NEAR(obs.height, s.true_height, 0.1) << ToString(centroid);
        std::printf("%s centroid: pixel error %.3f px, height error %.4f mm, ray-axis distance %.4f mm\n",
                    ToString(centroid).c_str(), (d.uv() - uv).norm(), obs.height - s.true_height,
                    obs.ray_axis_distance);
      }
    }
  }
}

TEST(HeightEstimator, JointsInterpolatedToTheFrameTime) {
  Scene s;
  HeightEstimator est(s.model, A320());
  // The cell moves linearly through the scene's joints at t = 1.0 s; the state stream samples at
  // 250 Hz, the frame is stamped between two samples.
  CellJoints rate;
  for (int j = 0; j < kCellJointCount; ++j) rate[j] = 0.01 * (j % 5 - 2);
  JointStateBuffer buf(512);
  for (int i = 0; i < 300; ++i) {
    const double t = 0.4 + 0.004 * i;
    buf.Push(t, s.q + (t - 1.0) * rate);
  }
  const Eigen::Vector3d p_WM = s.X_WP * s.p_PM_P;
  Eigen::Vector2d uv;
  ASSERT_TRUE(A320().Project(s.X_WC.inverse() * p_WM, &uv));
  HeightObservation obs;
  ASSERT_EQ(est.EstimateAt(uv, 1.0, buf, s.layer, &obs), HeightStatus::kOk);
  EXPECT_NEAR(obs.height, s.true_height, 1e-4);
  // 10 ms off: the joints differ, so does the answer (a frame/joint time mismatch matters).
  ASSERT_NE(est.EstimateAt(uv, 1.01, buf, s.layer, &obs), HeightStatus::kNoJointState);
  EXPECT_GT(std::abs(obs.height - s.true_height) + obs.ray_axis_distance, 0.05);
  EXPECT_EQ(est.EstimateAt(uv, 5.0, buf, s.layer, &obs), HeightStatus::kNoJointState);
  EXPECT_EQ(obs.joint_status, JointInterpolationStatus::kTooNew);
}

TEST(HeightEstimator, QualityDegenerateAndNoRay) {
  const CameraModel cam = A320();
  HeightEstimatorOptions o;
  // Camera at the origin looking along +x (z_C = x_W); torch axis vertical through (500, 0, 0).
  Eigen::Isometry3d X_WC = Eigen::Isometry3d::Identity();
  X_WC.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;  // columns x_C = -y_W, y_C = -z_W, z_C = x_W
  Eigen::Isometry3d X_WT = Eigen::Isometry3d::Identity();
  X_WT.linear() = RotY(M_PI);  // z_T = -z_W
  X_WT.translation() = Eigen::Vector3d(500, 0, 0);
  const Eigen::Isometry3d X_WP = Eigen::Isometry3d::Identity();
  HeightObservation obs;
  Eigen::Vector2d uv;
  ASSERT_TRUE(cam.Project(Eigen::Vector3d(0, 10, 500), &uv));  // 10 mm below the camera axis, on the torch axis
  ASSERT_EQ(HeightEstimator::Estimate(cam, o, uv, X_WT, X_WC, X_WP, {}, &obs), HeightStatus::kOk);
  EXPECT_NEAR(obs.p_WM.z(), -10.0, 1e-6);
  EXPECT_NEAR(obs.height, -10.0 - 4.0, 1e-6);
  // 5 mm beside the torch axis: the ray misses it by 5 mm.
  ASSERT_TRUE(cam.Project(Eigen::Vector3d(5, 10, 500), &uv));
  ASSERT_EQ(HeightEstimator::Estimate(cam, o, uv, X_WT, X_WC, X_WP, {}, &obs), HeightStatus::kPoorQuality);
  EXPECT_NEAR(obs.ray_axis_distance, 5.0, 1e-3);  // 5 mm x cos(ray angle)
  // Torch axis along the line of sight: degenerate.
  Eigen::Isometry3d X_WT2 = X_WT;
  X_WT2.linear() = RotY(M_PI / 2);  // z_T = -x_W... towards the camera
  EXPECT_EQ(HeightEstimator::Estimate(cam, o, uv, X_WT2, X_WC, X_WP, {}, &obs), HeightStatus::kDegenerate);
  // A corner pixel beyond the calibration's fold.
  EXPECT_EQ(HeightEstimator::Estimate(cam, o, Eigen::Vector2d(0, 0), X_WT, X_WC, X_WP, {}, &obs),
            HeightStatus::kNoRay);
  o.max_ray_axis_distance = 0;
  EXPECT_THROW(o.Validate(), InvalidArgument);
}

}  // namespace
}  // namespace arcloop
