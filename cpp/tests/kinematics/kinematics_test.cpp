// FK against poses computed by hand from docs/process.md, kinematics's axes and link offsets (a
// product of axis rotations written out here, independent of urdfdom/KDL), IK round trips,
// the positioner keeping a direction along gravity, pulses, limits and error cases.
#include "arcloop/kinematics/kinematics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::string Urdf(const char* name) { return std::string(ARCLOOP_SOURCE_DIR) + "/urdf/" + name; }

Eigen::Matrix3d Rot(const Eigen::Vector3d& k, double q) { return Eigen::AngleAxisd(q, k.normalized()).matrix(); }

// Serial chain by hand: X = prod_i [Trans(p_i) Rot(h_i, q_i)] * Trans(p_tool).
Eigen::Isometry3d HandChain(const std::vector<Eigen::Vector3d>& h, const std::vector<Eigen::Vector3d>& p,
                            const Eigen::Vector3d& p_tool, const Eigen::VectorXd& q) {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d x = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < h.size(); ++i) {
    x += R * p[i];
    R = R * Rot(h[i], q[static_cast<Eigen::Index>(i)]);
  }
  x += R * p_tool;
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = R;
  X.translation() = x;
  return X;
}

const std::vector<Eigen::Vector3d> kArmAxes = {{0, 0, 1}, {0, 1, 0}, {0, -1, 0}, {-1, 0, 0}, {0, -1, 0}, {-1, 0, 0}};

// The Yaskawa flange: z out of the flange (x_6), x down at zero: Ry(+90 deg).
Eigen::Matrix3d R6F() { return Rot(Eigen::Vector3d::UnitY(), kPi / 2); }

Eigen::Isometry3d HandMA2010Flange(const Eigen::VectorXd& q) {
  Eigen::Isometry3d X = HandChain(kArmAxes, {{0, 0, 0}, {150, 0, 0}, {0, 0, 760}, {1082, 0, 200}, {0, 0, 0}, {0, 0, 0}},
                                  {100, 0, 0}, q);
  X.linear() = X.linear() * R6F();
  return X;
}

Eigen::Isometry3d HandTorch(const Eigen::VectorXd& q) {
  Eigen::Isometry3d X_FT = Eigen::Isometry3d::Identity();
  Eigen::Matrix3d R;
  R << -0.927, 0, -0.375, 0, -1, 0, -0.375, 0, 0.927;
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  X_FT.linear() = svd.matrixU() * svd.matrixV().transpose();
  X_FT.translation() = Eigen::Vector3d(-44.37, 0, 470);
  return HandMA2010Flange(q) * X_FT;
}

Eigen::Isometry3d HandMA1440FlangeWorld(const Eigen::VectorXd& q) {
  Eigen::Isometry3d X = HandChain(kArmAxes, {{0, 0, 0}, {155, 0, 0}, {0, 0, 614}, {0, 0, 200}, {640, 0, 0}, {0, 0, 0}},
                                  {100, 0, 0}, q);
  X.linear() = X.linear() * R6F();
  Eigen::Isometry3d X_WB = Eigen::Isometry3d::Identity();
  X_WB.linear() = Eigen::Vector3d(-1, -1, 1).asDiagonal();
  X_WB.translation() = Eigen::Vector3d(2700, -340, 80);
  return X_WB * X;
}

Eigen::Isometry3d HandD500BTableWorld(const Eigen::VectorXd& q) {
  Eigen::Isometry3d X = HandChain({{0, -1, 0}, {0, 0, -1}}, {{0, 0, 380}, {0, 0, 150}}, {0, 0, 50}, q);
  X.translation() += Eigen::Vector3d(1651.8, -908.3, -807.2);
  return X;
}

void ExpectPoseNear(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double tol_mm, double tol_rot) {
  EXPECT_LT((a.translation() - b.translation()).norm(), tol_mm) << a.translation().transpose() << " vs "
                                                                << b.translation().transpose();
  EXPECT_LT((a.linear() - b.linear()).norm(), tol_rot) << a.linear() << "\nvs\n" << b.linear();
}

Eigen::VectorXd RandomWithin(const JointLimits& L, std::mt19937& rng, double margin = 0.1) {
  Eigen::VectorXd q(L.lower.size());
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    const double lo = std::isfinite(L.lower[i]) ? L.lower[i] + margin : -kPi;
    const double hi = std::isfinite(L.upper[i]) ? L.upper[i] - margin : kPi;
    q[i] = std::uniform_real_distribution<double>(lo, hi)(rng);
  }
  return q;
}

class KinematicsTest : public ::testing::Test {
 protected:
  CellModel cell_ = CellModel::FromUrdfFile(Urdf("cell.urdf"));
};

TEST_F(KinematicsTest, ZeroPosesFromTheLinkOffsets) {
  const Eigen::VectorXd z6 = Eigen::VectorXd::Zero(6);
  // Flange: 150 + 1082 + 100 forward, 760 + 200 up.
  EXPECT_LT((ForwardKinematics(cell_, Machine::kMA2010, z6, ToolFrame::kFlange).translation() -
             Eigen::Vector3d(1332, 0, 960)).norm(), 1e-9);
  // Torch: the flange z is world +x, the flange x is world -z: (-44.37, 0, 470) -> (+470, 0, +44.37).
  EXPECT_LT((ForwardKinematics(cell_, Machine::kMA2010, z6).translation() - Eigen::Vector3d(1802, 0, 1004.37)).norm(),
            1e-9);
  // MA1440 flange (895, 0, 814) in its base, base turned by pi and moved to (2700, -340, 80).
  EXPECT_LT((ForwardKinematics(cell_, Machine::kMA1440, z6, ToolFrame::kFlange).translation() -
             Eigen::Vector3d(2700 - 895, -340, 80 + 814)).norm(), 1e-9);
  // D500B table: 380 + 150 + 50 above its base.
  EXPECT_LT((ForwardKinematics(cell_, Machine::kD500B, Eigen::VectorXd::Zero(2)).translation() -
             Eigen::Vector3d(1651.8, -908.3, -807.2 + 580)).norm(), 1e-9);
}

TEST_F(KinematicsTest, ForwardKinematicsMatchesHandComputedChains) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::VectorXd q = RandomWithin(cell_.limits(Machine::kMA2010), rng, 0.0);
    ExpectPoseNear(ForwardKinematics(cell_, Machine::kMA2010, q, ToolFrame::kFlange), HandMA2010Flange(q), 1e-9, 1e-12);
    ExpectPoseNear(ForwardKinematics(cell_, Machine::kMA2010, q), HandTorch(q), 1e-6, 1e-9);
    const Eigen::VectorXd qc = RandomWithin(cell_.limits(Machine::kMA1440), rng, 0.0);
    ExpectPoseNear(ForwardKinematics(cell_, Machine::kMA1440, qc, ToolFrame::kFlange), HandMA1440FlangeWorld(qc), 1e-9,
                   1e-12);
    const Eigen::VectorXd qp = RandomWithin(cell_.limits(Machine::kD500B), rng, 0.0);
    ExpectPoseNear(ForwardKinematics(cell_, Machine::kD500B, qp), HandD500BTableWorld(qp), 1e-9, 1e-12);
  }
}

TEST_F(KinematicsTest, SingleMachineUrdfsAgreeWithTheCell) {
  const CellModel ma2010 = CellModel::FromUrdfFile(Urdf("ma2010.urdf"));
  EXPECT_TRUE(ma2010.has(Machine::kMA2010));
  EXPECT_FALSE(ma2010.has(Machine::kD500B));
  std::mt19937 rng(3);
  const Eigen::VectorXd q = RandomWithin(cell_.limits(Machine::kMA2010), rng);
  ExpectPoseNear(ForwardKinematics(ma2010, Machine::kMA2010, q), ForwardKinematics(cell_, Machine::kMA2010, q), 1e-9,
                 1e-12);
  const CellModel d500b = CellModel::FromUrdfFile(Urdf("d500b.urdf"));
  const Eigen::Vector2d qp(0.3, 1.0);
  ExpectPoseNear(cell_.X_WB(Machine::kD500B) * ForwardKinematics(d500b, Machine::kD500B, qp),
                 ForwardKinematics(cell_, Machine::kD500B, qp), 1e-9, 1e-12);
  EXPECT_TRUE(CellModel::FromUrdfFile(Urdf("ma1440.urdf")).has(Machine::kMA1440));
}

TEST_F(KinematicsTest, LimitsComeFromTheUrdf) {
  const JointLimits& L = cell_.limits(Machine::kMA2010);
  EXPECT_DOUBLE_EQ(L.lower[1], -1.8326);
  EXPECT_DOUBLE_EQ(L.upper[2], 2.79253);
  EXPECT_DOUBLE_EQ(L.upper[5], 3.665);
  EXPECT_DOUBLE_EQ(L.velocity[5], 10.65);
  const JointLimits& P = cell_.limits(Machine::kD500B);
  EXPECT_DOUBLE_EQ(P.upper[0], 1.65806);
  EXPECT_TRUE(std::isinf(P.upper[1]));
  EXPECT_DOUBLE_EQ(P.velocity[1], 2.8);
  EXPECT_EQ(cell_.joint_names(Machine::kMA2010).front(), "ma2010_joint_1");
}

TEST_F(KinematicsTest, InverseKinematicsRoundTrips) {
  std::mt19937 rng(11);
  int solved = 0;
  for (int trial = 0; trial < 100; ++trial) {
    const Eigen::VectorXd q = RandomWithin(cell_.limits(Machine::kMA2010), rng, 0.2);
    const Eigen::Isometry3d X = ForwardKinematics(cell_, Machine::kMA2010, q);
    Eigen::VectorXd seed = q;
    for (Eigen::Index i = 0; i < 6; ++i) seed[i] += std::uniform_real_distribution<double>(-0.1, 0.1)(rng);
    const IkResult r = InverseKinematics(cell_, Machine::kMA2010, X, seed);
    ASSERT_NE(r.info.status, IkStatus::kInvalidInput);
    if (!r.ok()) continue;
    ++solved;
    const Eigen::Isometry3d X2 = ForwardKinematics(cell_, Machine::kMA2010, r.q);
    EXPECT_LT((X2.translation() - X.translation()).norm(), 1e-6);
    EXPECT_LT((X2.linear() - X.linear()).norm(), 1e-8);
    EXPECT_TRUE(WithinLimits(cell_, Machine::kMA2010, r.q));
  }
  EXPECT_GE(solved, 95);
}

// A path followed tick by tick: the seed (the last tick's joints) is within a millimetre of the target.
// Newton from the seed finds the solution of the seed's branch in a few steps (no global solver), at
// the tolerances of the full solver.
TEST_F(KinematicsTest, InverseKinematicsFromANearSeedStaysOnItsBranchInAFewSteps) {
  std::mt19937 rng(12);
  for (int trial = 0; trial < 100; ++trial) {
    const Eigen::VectorXd q = RandomWithin(cell_.limits(Machine::kMA2010), rng, 0.2);
    const Eigen::Isometry3d X = ForwardKinematics(cell_, Machine::kMA2010, q);
    Eigen::VectorXd seed = q;
    for (Eigen::Index i = 0; i < 6; ++i) seed[i] += std::uniform_real_distribution<double>(-2e-4, 2e-4)(rng);
    const IkResult r = InverseKinematics(cell_, Machine::kMA2010, X, seed);
    ASSERT_EQ(r.info.status, IkStatus::kSolved) << trial;
    EXPECT_EQ(r.info.attempts, 1);
    EXPECT_LE(r.info.iterations, 4) << trial;
    EXPECT_LT((r.q - q).norm(), 1e-7) << trial;   // the seed's branch, not another solution
    EXPECT_LE(r.info.position_error_mm, IkOptions{}.position_tolerance_mm);
    EXPECT_LE(r.info.rotation_error_rad, IkOptions{}.rotation_tolerance_rad);
  }
}

TEST_F(KinematicsTest, InverseKinematicsReportsAnUnreachablePose) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.translation() = Eigen::Vector3d(5000, 0, 0);  // beyond the 2 m reach
  IkOptions opt;
  opt.max_retries = 2;
  const IkResult r = InverseKinematics(cell_, Machine::kMA2010, X, Eigen::VectorXd::Zero(6), opt);
  EXPECT_EQ(r.info.status, IkStatus::kNotConverged);
  EXPECT_GT(r.info.position_error_mm, 1000.0);
  EXPECT_EQ(InverseKinematics(cell_, Machine::kMA2010, X, Eigen::VectorXd::Zero(5)).info.status,
            IkStatus::kInvalidInput);
}

TEST_F(KinematicsTest, PositionerTurnsAnyUpperDirectionAlongGravity) {
  std::mt19937 rng(5);
  std::normal_distribution<double> g;
  for (int trial = 0; trial < 200; ++trial) {
    Eigen::Vector3d n(g(rng), g(rng), std::abs(g(rng)) + 0.2);
    n.normalize();
    const Eigen::Vector2d seed(0.0, std::uniform_real_distribution<double>(-3, 3)(rng));
    const IkResult r = PositionerIk(cell_, n, seed);
    ASSERT_EQ(r.info.status, IkStatus::kSolved) << n.transpose();
    const Eigen::Vector3d up = ForwardKinematics(cell_, Machine::kD500B, r.q).linear() * n;
    EXPECT_LT(std::atan2(up.cross(Eigen::Vector3d::UnitZ()).norm(), up.z()), 1e-12);
    EXPECT_LT(std::abs(r.q[1] - seed[1]), kPi + 1e-9);  // the branch near the seed
  }
  // The part's normal along the turntable axis: no tilt, the turntable stays at its seed.
  const IkResult r0 = PositionerIk(cell_, Eigen::Vector3d::UnitZ(), Eigen::Vector2d(0.0, 0.7));
  EXPECT_NEAR(r0.q[0], 0.0, 1e-12);
  EXPECT_NEAR(r0.q[1], 0.7, 1e-12);
  // A normal tilted by 30 deg towards -x: tilt by -30 deg about -y with the turntable at 0
  // (hand: Rot(-y, q0) (-sin30, 0, cos30) = z for q0 = -30 deg), or +30 deg with the table at pi.
  const IkResult r30 = PositionerIk(cell_, Eigen::Vector3d(-0.5, 0, std::sqrt(3.0) / 2), Eigen::Vector2d(0, 0));
  EXPECT_NEAR(r30.q[0], -kPi / 6, 1e-12);
  EXPECT_NEAR(r30.q[1], 0.0, 1e-12);
  // Beyond the tilt limit (95 deg): no solution within limits.
  const IkResult rbad = PositionerIk(cell_, Eigen::Vector3d(0, 0, -1), Eigen::Vector2d(0, 0));
  EXPECT_NE(rbad.info.status, IkStatus::kSolved);
}

TEST_F(KinematicsTest, PulsesRoundTripAndUseTheDx200Scale) {
  Eigen::VectorXd q = Eigen::VectorXd::Zero(6);
  q[0] = kPi / 2;
  q[5] = -kPi / 4;
  const Eigen::VectorXi p = JointsToPulses(cell_, Machine::kMA2010, q);
  EXPECT_EQ(p[0], static_cast<int>(std::lround(90 * 1341.380)));
  EXPECT_EQ(p[5], static_cast<int>(std::lround(-45 * 454.754)));
  std::mt19937 rng(2);
  for (Machine m : {Machine::kMA2010, Machine::kMA1440, Machine::kD500B}) {
    const Eigen::VectorXd qr = RandomWithin(cell_.limits(m), rng);
    const Eigen::VectorXd back = PulsesToJoints(cell_, m, JointsToPulses(cell_, m, qr));
    const Eigen::VectorXd half_pulse = (0.5 / cell_.pulses_per_degree(m).array() * kPi / 180).matrix();
    EXPECT_TRUE(((back - qr).cwiseAbs().array() <= half_pulse.array() + 1e-15).all());
  }
}

TEST_F(KinematicsTest, CameraRobotLooksAtTheTorchFrom500mm15DegreesDown) {
  // The torch TCP at a welding pose (torch down) near the positioner.
  Eigen::VectorXd q(6);
  q << -0.45, 0.55, -0.25, 0.0, -1.6, 0.0;
  const Eigen::Vector3d p_WT = ForwardKinematics(cell_, Machine::kMA2010, q).translation();
  const Eigen::Vector3d to_base = cell_.X_WB(Machine::kMA1440).translation() - p_WT;
  const double azimuth = std::atan2(to_base.y(), to_base.x());
  const Eigen::Isometry3d X_WC = CameraViewPose(p_WT, 500.0, 15.0 * kPi / 180, azimuth);
  // By hand: the target is 500 mm along the optical axis, which dips 15 deg.
  const Eigen::Vector3d p_CT = X_WC.inverse() * p_WT;
  EXPECT_LT((p_CT - Eigen::Vector3d(0, 0, 500)).norm(), 1e-9);
  EXPECT_NEAR(std::asin(-X_WC.linear()(2, 2)), 15.0 * kPi / 180, 1e-12);
  EXPECT_NEAR(X_WC.linear()(2, 0), 0.0, 1e-12);  // image x horizontal
  // The MA1440 reaches it from a seed near its zero pose.
  Eigen::VectorXd seed(6);
  const Eigen::Vector3d p_BT = cell_.X_WB(Machine::kMA1440).inverse() * p_WT;
  seed << std::atan2(p_BT.y(), p_BT.x()), 0.3, 0.0, 0.0, -0.5, 0.0;
  const IkResult r = InverseKinematics(cell_, Machine::kMA1440, X_WC, seed);
  ASSERT_TRUE(r.ok()) << IkStatusName(r.info.status) << " " << r.info.position_error_mm;
  EXPECT_LT((ForwardKinematics(cell_, Machine::kMA1440, r.q).translation() - X_WC.translation()).norm(), 1e-6);
}

TEST(KinematicsErrors, BadInputNamesTheProblem) {
  EXPECT_THROW(CellModel::FromUrdfFile("/nonexistent/cell.urdf"), InvalidArgument);
  EXPECT_THROW(CellModel::FromUrdfString("<robot"), InvalidArgument);
  try {
    CellModel::FromUrdfString("<robot name='x'><link name='a'/></robot>", "x.urdf");
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("no machine"), std::string::npos) << e.what();
  }
  const CellModel cell = CellModel::FromUrdfFile(Urdf("ma2010.urdf"));
  EXPECT_THROW(ForwardKinematics(cell, Machine::kMA2010, Eigen::VectorXd::Zero(5)), InvalidArgument);
  EXPECT_THROW(ForwardKinematics(cell, Machine::kD500B, Eigen::VectorXd::Zero(2)), InvalidArgument);
}

}  // namespace
}  // namespace arcloop
