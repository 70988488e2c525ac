// Kinematics timing: our FK (KDL segments, no allocation; the per-frame path of the height
// estimator) against a hand-written Eigen product of axis rotations, and seeded IK (the planner's
// use: each point seeded from the previous one) against IK from a cold seed. Medians of 9 runs.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "arcloop/kinematics/kinematics.h"

namespace {

using arcloop::Machine;

double MedianNsPerCall(int calls, const std::function<void(int)>& f) {
  std::vector<double> runs;
  for (int r = 0; r < 9; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < calls; ++i) f(i);
    const auto t1 = std::chrono::steady_clock::now();
    runs.push_back(std::chrono::duration<double, std::nano>(t1 - t0).count() / calls);
  }
  std::sort(runs.begin(), runs.end());
  return runs[runs.size() / 2];
}

Eigen::Vector3d HandTorch(const Eigen::VectorXd& q) {
  static const Eigen::Vector3d h[6] = {{0, 0, 1}, {0, 1, 0}, {0, -1, 0}, {-1, 0, 0}, {0, -1, 0}, {-1, 0, 0}};
  static const Eigen::Vector3d p[6] = {{0, 0, 0}, {150, 0, 0}, {0, 0, 760}, {1082, 0, 200}, {0, 0, 0}, {0, 0, 0}};
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d x = Eigen::Vector3d::Zero();
  for (int i = 0; i < 6; ++i) {
    x += R * p[i];
    R = R * Eigen::AngleAxisd(q[i], h[i]).matrix();
  }
  return x + R * Eigen::Vector3d(100 + 470, 0, 44.37);
}

}  // namespace

int main() {
  const arcloop::CellModel cell = arcloop::CellModel::FromUrdfFile(std::string(ARCLOOP_SOURCE_DIR) + "/urdf/cell.urdf");
  std::vector<Eigen::VectorXd> qs;
  for (int i = 0; i < 256; ++i) {
    Eigen::VectorXd q(6);
    for (int j = 0; j < 6; ++j) q[j] = 0.5 * std::sin(0.37 * i + j);
    qs.push_back(q);
  }
  volatile double sink = 0;
  const double fk = MedianNsPerCall(200000, [&](int i) {
    sink = sink + arcloop::ForwardKinematics(cell, Machine::kMA2010, qs[i & 255]).translation().x();
  });
  const double hand = MedianNsPerCall(200000, [&](int i) { sink = sink + HandTorch(qs[i & 255]).x(); });
  std::printf("kinematics_bench: FK MA2010 torch    %8.1f ns/call   baseline hand-written Eigen chain %8.1f ns/call"
              "   ratio %.2f\n", fk, hand, fk / hand);

  // A torch path: 200 points 1 mm apart, IK seeded from the previous solution vs from a cold seed.
  Eigen::VectorXd q0(6);
  q0 << -0.45, 0.55, -0.25, 0.0, -1.6, 0.0;
  const Eigen::Isometry3d X0 = arcloop::ForwardKinematics(cell, Machine::kMA2010, q0);
  std::vector<Eigen::Isometry3d> path;
  for (int i = 0; i < 200; ++i) {
    Eigen::Isometry3d X = X0;
    X.translation() += Eigen::Vector3d(25 * std::cos(i * 0.04), 25 * std::sin(i * 0.04), 0);
    path.push_back(X);
  }
  Eigen::VectorXd seed = q0;
  int ok_seeded = 0, ok_cold = 0;
  const double seeded = MedianNsPerCall(200, [&](int i) {
    const arcloop::IkResult r = arcloop::InverseKinematics(cell, Machine::kMA2010, path[i], seed);
    if (r.ok()) {
      seed = r.q;
      ++ok_seeded;
    }
  });
  Eigen::VectorXd cold(6);
  cold << 0.0, 0.3, 0.0, 0.0, -1.5, 0.0;
  const double cold_ns = MedianNsPerCall(200, [&](int i) {
    ok_cold += arcloop::InverseKinematics(cell, Machine::kMA2010, path[i], cold).ok();
  });
  std::printf("kinematics_bench: IK seeded path     %8.1f us/point  baseline cold seed %8.1f us/point"
              "   ratio %.2f   (solved %d/%d vs %d/%d)\n",
              seeded / 1e3, cold_ns / 1e3, seeded / cold_ns, ok_seeded, 9 * 200, ok_cold, 9 * 200);
  return sink == 12345.0 ? 1 : 0;
}
