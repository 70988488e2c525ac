// Cell kinematics from urdfdom into KDL chains (see arcloop/kinematics/kinematics.h; frame letters:
// docs/frames.md).
//
// The KDL tree is built here from urdfdom's model, like kdl_parser does, but in mm: a URDF
// joint with origin (p, R) and axis a becomes KDL::Joint(p_mm, R*a) with tip frame (R, p_mm),
// so the parent->child pose is Trans(p) * R * Rot(a, q) as URDF defines it.
#include "arcloop/kinematics/kinematics.h"

#include <kdl/chain.hpp>
#include <kdl/chainiksolverpos_lma.hpp>
#include <kdl/chainjnttojacsolver.hpp>
#include <kdl/jacobian.hpp>
#include <kdl/frames.hpp>
#include <kdl/jntarray.hpp>
#include <kdl/tree.hpp>
#include <urdf_model/model.h>
#include <urdf_parser/urdf_parser.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>

#include "arcloop/util/throw.h"

namespace arcloop {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();

// The DX200 encoder scale of docs/process.md, kinematics (pulses per degree), the one place it lives.
const double kPulsesMA2010[6] = {1341.380, 1907.674, 1592.889, 1022.862, 980.239, 454.754};
const double kPulsesMA1440[6] = {1435.350, 1300.317, 1422.222, 969.956, 980.239, 454.754};
const double kPulsesD500B[2] = {1994.297, 1376.711};

// Links that name each machine's chain in the URDF.
struct MachineLinks {
  const char* base;
  const char* flange;
  const char* tool;
};
MachineLinks LinksOf(Machine m) {
  switch (m) {
    case Machine::kMA2010: return {"ma2010_base_link", "ma2010_flange", "ma2010_torch_tcp"};
    case Machine::kMA1440: return {"ma1440_base_link", "ma1440_flange", "ma1440_camera"};
    case Machine::kD500B: return {"d500b_base_link", "d500b_link_2", "d500b_table"};
  }
  return {"", "", ""};
}

Eigen::Isometry3d ToEigen(const KDL::Frame& f) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) X.linear()(r, c) = f.M(r, c);
    X.translation()(r) = f.p(r);
  }
  return X;
}

KDL::Frame ToKdl(const Eigen::Isometry3d& X) {
  const auto& R = X.linear();
  return KDL::Frame(KDL::Rotation(R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2), R(2, 0), R(2, 1), R(2, 2)),
                    KDL::Vector(X.translation()(0), X.translation()(1), X.translation()(2)));
}

KDL::Frame ToKdlMm(const urdf::Pose& pose) {
  double x, y, z, w;
  pose.rotation.getQuaternion(x, y, z, w);
  return KDL::Frame(KDL::Rotation::Quaternion(x, y, z, w),
                    KDL::Vector(pose.position.x * 1000.0, pose.position.y * 1000.0, pose.position.z * 1000.0));
}

void AddChildren(const urdf::LinkConstSharedPtr& link, KDL::Tree& tree) {
  for (const auto& child : link->child_links) {
    const auto& j = child->parent_joint;
    const KDL::Frame origin = ToKdlMm(j->parent_to_joint_origin_transform);  // the joint in the parent link
    KDL::Joint kj;
    switch (j->type) {
      case urdf::Joint::REVOLUTE:
      case urdf::Joint::CONTINUOUS: {
        const KDL::Vector axis(j->axis.x, j->axis.y, j->axis.z);
        kj = KDL::Joint(j->name, origin.p, origin.M * axis, KDL::Joint::RotAxis);
        break;
      }
      case urdf::Joint::FIXED:
        kj = KDL::Joint(j->name, KDL::Joint::None);
        break;
      default:
        ARCLOOP_THROW_UNLESS(false, "joint '", j->name, "': only revolute, continuous and fixed joints are supported");
    }
    tree.addSegment(KDL::Segment(child->name, kj, origin), link->name);
    AddChildren(child, tree);
  }
}

// Applies one chain's segments to q (no allocation).
KDL::Frame ChainPose(const KDL::Chain& chain, const Eigen::VectorXd& q) {
  KDL::Frame X = KDL::Frame::Identity();
  int j = 0;
  for (unsigned int s = 0; s < chain.getNrOfSegments(); ++s) {
    const KDL::Segment& seg = chain.getSegment(s);
    if (seg.getJoint().getType() == KDL::Joint::None) {
      X = X * seg.pose(0.0);
    } else {
      X = X * seg.pose(q[j++]);
    }
  }
  return X;
}

Eigen::Matrix3d RotAxis(const Eigen::Vector3d& k, double q) { return Eigen::AngleAxisd(q, k).matrix(); }

// Angle of a rotation, accurate near identity (no acos).
double RotationAngle(const Eigen::Matrix3d& R) {
  const Eigen::Quaterniond q(R);
  return 2.0 * std::atan2(q.vec().norm(), std::abs(q.w()));
}

// Angle between two vectors, accurate near 0.
double AngleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

double WrapTowards(double x, double seed) { return x - 2.0 * kPi * std::round((x - seed) / (2.0 * kPi)); }

}  // namespace

// FK as a straight-line program: X = prod_j [T_j Rot(a_j, q_j)] * tail (URDF semantics, mm);
// evaluated with Eigen, no allocation (about 4x faster than stepping through KDL segments).
struct FkStep {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  Eigen::Vector3d a = Eigen::Vector3d::UnitZ();
};
struct FkProgram {
  std::vector<FkStep> steps;
  Eigen::Isometry3d tail = Eigen::Isometry3d::Identity();

  static FkProgram FromChain(const KDL::Chain& chain) {
    FkProgram prog;
    Eigen::Isometry3d acc = Eigen::Isometry3d::Identity();
    for (unsigned int s = 0; s < chain.getNrOfSegments(); ++s) {
      const KDL::Segment& seg = chain.getSegment(s);
      const Eigen::Isometry3d T = ToEigen(seg.getFrameToTip());
      if (seg.getJoint().getType() == KDL::Joint::None) {
        acc = acc * T;
        continue;
      }
      const KDL::Vector k = seg.getJoint().JointAxis();  // in the parent frame = R * a
      FkStep step;
      step.T = acc * T;
      step.a = T.linear().transpose() * Eigen::Vector3d(k.x(), k.y(), k.z());
      prog.steps.push_back(step);
      acc = Eigen::Isometry3d::Identity();
    }
    prog.tail = acc;
    return prog;
  }

  Eigen::Isometry3d Eval(const Eigen::VectorXd& q) const {
    Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
    for (size_t j = 0; j < steps.size(); ++j) {
      X = X * steps[j].T;
      X.linear() = X.linear() * Eigen::AngleAxisd(q[static_cast<Eigen::Index>(j)], steps[j].a).toRotationMatrix();
    }
    return X * tail;
  }
};

struct MachineData {
  bool present = false;
  FkProgram fk_flange;
  FkProgram fk_tool;
  KDL::Chain chain_flange;  // base -> flange, mm
  KDL::Chain chain_tool;    // base -> tool, mm
  std::vector<std::string> joint_names;
  JointLimits limits;
  Eigen::VectorXd pulses_per_degree;
  Eigen::Isometry3d X_WB = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d X_FTool = Eigen::Isometry3d::Identity();
  // Rotation structure of the chain for the closed-form positioner IK:
  // R_B<tool>(q) = R_fixed[0] Rot(a[0], q0) R_fixed[1] Rot(a[1], q1) ... R_fixed[n]
  // (R_fixed[i]: the fixed rotation before joint i; R_fixed[n]: after the last joint)
  std::vector<Eigen::Matrix3d> R_fixed;
  std::vector<Eigen::Vector3d> a;
};

struct CellModel::Impl {
  std::string source;
  std::array<MachineData, 3> machines;

  const MachineData& get(Machine m) const {
    const MachineData& d = machines[static_cast<int>(m)];
    ARCLOOP_THROW_UNLESS(d.present, source, ": the URDF has no ", MachineName(m), " (expected links ",
                         LinksOf(m).base, " .. ", LinksOf(m).tool, ")");
    return d;
  }
};

const char* MachineName(Machine m) {
  switch (m) {
    case Machine::kMA2010: return "ma2010";
    case Machine::kMA1440: return "ma1440";
    case Machine::kD500B: return "d500b";
  }
  return "?";
}

Eigen::VectorXd DefaultPulsesPerDegree(Machine m) {
  switch (m) {
    case Machine::kMA2010: return Eigen::Map<const Eigen::VectorXd>(kPulsesMA2010, 6);
    case Machine::kMA1440: return Eigen::Map<const Eigen::VectorXd>(kPulsesMA1440, 6);
    case Machine::kD500B: return Eigen::Map<const Eigen::VectorXd>(kPulsesD500B, 2);
  }
  return {};
}

const char* IkStatusName(IkStatus s) {
  switch (s) {
    case IkStatus::kSolved: return "solved";
    case IkStatus::kOutsideLimits: return "outside_limits";
    case IkStatus::kNotConverged: return "not_converged";
    case IkStatus::kInvalidInput: return "invalid_input";
  }
  return "?";
}

CellModel CellModel::FromUrdfFile(const std::string& path, const Options& options) {
  std::ifstream in(path);
  ARCLOOP_THROW_UNLESS(in.good(), path, ": cannot read the URDF");
  std::stringstream ss;
  ss << in.rdbuf();
  return FromUrdfString(ss.str(), path, options);
}

CellModel CellModel::FromUrdfString(const std::string& xml, const std::string& source, const Options& options) {
  urdf::ModelInterfaceSharedPtr urdf = urdf::parseURDF(xml);
  ARCLOOP_THROW_UNLESS(urdf != nullptr, source, ": not a valid URDF (urdfdom could not parse it)");
  urdf::LinkConstSharedPtr root = urdf->getRoot();
  ARCLOOP_THROW_UNLESS(root != nullptr, source, ": the URDF has no root link");
  KDL::Tree tree(root->name);
  AddChildren(root, tree);

  auto impl = std::make_shared<Impl>();
  impl->source = source;
  bool any = false;
  for (int mi = 0; mi < 3; ++mi) {
    const Machine m = static_cast<Machine>(mi);
    const MachineLinks links = LinksOf(m);
    MachineData& d = impl->machines[mi];
    if (urdf->getLink(links.base) == nullptr) continue;
    ARCLOOP_THROW_UNLESS(urdf->getLink(links.tool) != nullptr, source, ": ", MachineName(m), " has base link ",
                         links.base, " but no tool link ", links.tool);
    ARCLOOP_THROW_UNLESS(tree.getChain(links.base, links.flange, d.chain_flange), source, ": no chain from ",
                         links.base, " to ", links.flange);
    ARCLOOP_THROW_UNLESS(tree.getChain(links.base, links.tool, d.chain_tool), source, ": no chain from ",
                         links.base, " to ", links.tool);
    KDL::Chain flange_to_tool;
    ARCLOOP_THROW_UNLESS(tree.getChain(links.flange, links.tool, flange_to_tool), source, ": no chain from ",
                         links.flange, " to ", links.tool);
    ARCLOOP_THROW_UNLESS(flange_to_tool.getNrOfJoints() == 0, source, ": ", MachineName(m),
                         ": moving joints between the flange and the tool");
    d.X_FTool = ToEigen(ChainPose(flange_to_tool, Eigen::VectorXd()));
    if (links.base != root->name) {
      KDL::Chain world_to_base;
      ARCLOOP_THROW_UNLESS(tree.getChain(root->name, links.base, world_to_base), source, ": no chain from ",
                           root->name, " to ", links.base);
      ARCLOOP_THROW_UNLESS(world_to_base.getNrOfJoints() == 0, source, ": ", MachineName(m),
                           ": moving joints between the world and the base");
      d.X_WB = ToEigen(ChainPose(world_to_base, Eigen::VectorXd()));
    }
    const int n = static_cast<int>(d.chain_tool.getNrOfJoints());
    const int expected = m == Machine::kD500B ? 2 : 6;
    ARCLOOP_THROW_UNLESS(n == expected, source, ": ", MachineName(m), " has ", n, " moving joints, expected ",
                         expected);
    d.limits.lower.resize(n);
    d.limits.upper.resize(n);
    d.limits.velocity.resize(n);
    Eigen::Matrix3d R_acc = Eigen::Matrix3d::Identity();
    int j = 0;
    for (unsigned int s = 0; s < d.chain_tool.getNrOfSegments(); ++s) {
      const KDL::Segment& seg = d.chain_tool.getSegment(s);
      const KDL::Frame tip = seg.getFrameToTip();  // the joint origin (rotation of pose(0))
      const Eigen::Matrix3d R_tip = ToEigen(tip).linear();
      if (seg.getJoint().getType() == KDL::Joint::None) {
        R_acc = R_acc * R_tip;
        continue;
      }
      const urdf::JointConstSharedPtr uj = urdf->getJoint(seg.getJoint().getName());
      d.joint_names.push_back(uj->name);
      if (uj->type == urdf::Joint::CONTINUOUS) {
        d.limits.lower[j] = -kInf;
        d.limits.upper[j] = kInf;
      } else {
        ARCLOOP_THROW_UNLESS(uj->limits != nullptr, source, ": joint '", uj->name, "' has no <limit>");
        ARCLOOP_THROW_UNLESS(uj->limits->lower < uj->limits->upper, source, ": joint '", uj->name,
                             "': lower limit ", uj->limits->lower, " is not below upper limit ", uj->limits->upper);
        d.limits.lower[j] = uj->limits->lower;
        d.limits.upper[j] = uj->limits->upper;
      }
      ARCLOOP_THROW_UNLESS(uj->limits != nullptr && uj->limits->velocity > 0, source, ": joint '", uj->name,
                           "' needs a positive velocity limit");
      d.limits.velocity[j] = uj->limits->velocity;
      d.R_fixed.push_back(R_acc * R_tip);
      d.a.push_back(Eigen::Vector3d(uj->axis.x, uj->axis.y, uj->axis.z).normalized());
      R_acc = Eigen::Matrix3d::Identity();
      ++j;
    }
    d.R_fixed.push_back(R_acc);
    d.fk_flange = FkProgram::FromChain(d.chain_flange);
    d.fk_tool = FkProgram::FromChain(d.chain_tool);
    const Eigen::VectorXd& ppd = options.pulses_per_degree[mi];
    d.pulses_per_degree = ppd.size() > 0 ? ppd : DefaultPulsesPerDegree(m);
    ARCLOOP_THROW_UNLESS(d.pulses_per_degree.size() == n, source, ": ", MachineName(m), ": ",
                         d.pulses_per_degree.size(), " pulses-per-degree values for ", n, " joints");
    ARCLOOP_THROW_UNLESS((d.pulses_per_degree.array() > 0).all(), source, ": ", MachineName(m),
                         ": pulses per degree must be positive");
    d.present = true;
    any = true;
  }
  ARCLOOP_THROW_UNLESS(any, source, ": no machine found (expected a link ma2010_base_link, ma1440_base_link or ",
                       "d500b_base_link)");
  return CellModel(std::move(impl));
}

bool CellModel::has(Machine m) const { return impl_->machines[static_cast<int>(m)].present; }
int CellModel::num_joints(Machine m) const { return static_cast<int>(impl_->get(m).joint_names.size()); }
const std::vector<std::string>& CellModel::joint_names(Machine m) const { return impl_->get(m).joint_names; }
const JointLimits& CellModel::limits(Machine m) const { return impl_->get(m).limits; }
const Eigen::VectorXd& CellModel::pulses_per_degree(Machine m) const { return impl_->get(m).pulses_per_degree; }
const Eigen::Isometry3d& CellModel::X_WB(Machine m) const { return impl_->get(m).X_WB; }
const Eigen::Isometry3d& CellModel::X_FTool(Machine m) const { return impl_->get(m).X_FTool; }
const std::string& CellModel::source() const { return impl_->source; }

Eigen::Isometry3d ForwardKinematicsInBase(const CellModel& model, Machine m, const Eigen::VectorXd& q,
                                          ToolFrame frame) {
  const MachineData& d = model.impl().get(m);
  ARCLOOP_THROW_UNLESS(q.size() == static_cast<Eigen::Index>(d.joint_names.size()), MachineName(m), ": q has ",
                       q.size(), " values, expected ", d.joint_names.size());
  return (frame == ToolFrame::kTool ? d.fk_tool : d.fk_flange).Eval(q);
}

Eigen::Isometry3d ForwardKinematics(const CellModel& model, Machine m, const Eigen::VectorXd& q, ToolFrame frame) {
  const MachineData& d = model.impl().get(m);
  ARCLOOP_THROW_UNLESS(q.size() == static_cast<Eigen::Index>(d.joint_names.size()), MachineName(m), ": q has ",
                       q.size(), " values, expected ", d.joint_names.size());
  return d.X_WB * (frame == ToolFrame::kTool ? d.fk_tool : d.fk_flange).Eval(q);
}

bool WithinLimits(const CellModel& model, Machine m, const Eigen::VectorXd& q, double tol) {
  const JointLimits& L = model.limits(m);
  ARCLOOP_THROW_UNLESS(q.size() == L.lower.size(), MachineName(m), ": q has ", q.size(), " values, expected ",
                       L.lower.size());
  return ((q.array() >= L.lower.array() - tol) && (q.array() <= L.upper.array() + tol)).all();
}

Eigen::VectorXi JointsToPulses(const CellModel& model, Machine m, const Eigen::VectorXd& q) {
  const Eigen::VectorXd& ppd = model.pulses_per_degree(m);
  ARCLOOP_THROW_UNLESS(q.size() == ppd.size(), MachineName(m), ": q has ", q.size(), " values, expected ", ppd.size());
  ARCLOOP_THROW_UNLESS(q.allFinite(), MachineName(m), ": joint values must be finite");
  Eigen::VectorXi p(q.size());
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    const double v = std::round(q[i] * 180.0 / kPi * ppd[i]);
    ARCLOOP_THROW_UNLESS(std::abs(v) < 2147483647.0, MachineName(m), ": joint ", i + 1, " = ", q[i],
                         " rad does not fit an int32 pulse count");
    p[i] = static_cast<int>(v);
  }
  return p;
}

Eigen::VectorXd PulsesToJoints(const CellModel& model, Machine m, const Eigen::VectorXi& pulses) {
  const Eigen::VectorXd& ppd = model.pulses_per_degree(m);
  ARCLOOP_THROW_UNLESS(pulses.size() == ppd.size(), MachineName(m), ": ", pulses.size(), " pulse values, expected ",
                       ppd.size());
  return (pulses.cast<double>().array() / ppd.array() * kPi / 180.0).matrix();
}

namespace {

// Wraps each joint by 2*pi towards the seed and, when that leaves the limits, into them.
Eigen::VectorXd WrapIntoLimits(const Eigen::VectorXd& q, const Eigen::VectorXd& seed, const JointLimits& L) {
  Eigen::VectorXd out = q;
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    double x = WrapTowards(q[i], seed[i]);
    if (x < L.lower[i] || x > L.upper[i]) {
      double best = x, best_d = kInf;
      for (int k = -3; k <= 3; ++k) {
        const double c = x + 2.0 * kPi * k;
        if (c >= L.lower[i] && c <= L.upper[i] && std::abs(c - seed[i]) < best_d) {
          best = c;
          best_d = std::abs(c - seed[i]);
        }
      }
      x = best;
    }
    out[i] = x;
  }
  return out;
}

void PoseError(const Eigen::Isometry3d& X, const Eigen::Isometry3d& target, double* pos, double* rot) {
  *pos = (X.translation() - target.translation()).norm();
  *rot = RotationAngle(X.linear().transpose() * target.linear());
}

// Gauss-Newton steps on an accurate pose error (quaternion log), which converge quadratically near a
// solution; stops when not near one (the caller's solver failed or the seed is far: returns -1) or when
// converged. Returns the steps taken.
int NewtonSteps(const KDL::Chain& chain, KDL::ChainJntToJacSolver& jac_solver, KDL::Jacobian& jac,
                const Eigen::Isometry3d& X_B_target, KDL::JntArray& q, int max_steps) {
  int steps = 0;
  for (; steps < max_steps; ++steps) {
    const Eigen::Isometry3d X = ToEigen(ChainPose(chain, q.data));
    Eigen::Matrix<double, 6, 1> e;
    e.head<3>() = X_B_target.translation() - X.translation();
    const Eigen::AngleAxisd aa(Eigen::Quaterniond(X_B_target.linear() * X.linear().transpose()));
    e.tail<3>() = aa.axis() * aa.angle();
    if (!e.allFinite() || e.head<3>().norm() > 1.0 || e.tail<3>().norm() > 1e-2) return -1;  // not near
    if (e.head<3>().norm() < 1e-11 && e.tail<3>().norm() < 1e-14) break;
    jac_solver.JntToJac(q, jac);
    q.data += jac.data.completeOrthogonalDecomposition().solve(e);
  }
  return steps;
}

}  // namespace

IkResult InverseKinematics(const CellModel& model, Machine m, const Eigen::Isometry3d& X_W_target,
                           const Eigen::VectorXd& q_seed, const IkOptions& options, ToolFrame frame) {
  IkResult result;
  const MachineData& d = model.impl().get(m);
  const int n = static_cast<int>(d.joint_names.size());
  if (m == Machine::kD500B || q_seed.size() != n || !q_seed.allFinite() || !X_W_target.matrix().allFinite()) {
    result.q = q_seed;
    result.info.status = IkStatus::kInvalidInput;
    return result;
  }
  const Eigen::Isometry3d X_B_target = d.X_WB.inverse() * X_W_target;
  const KDL::Frame target = ToKdl(X_B_target);
  const KDL::Chain& chain = frame == ToolFrame::kTool ? d.chain_tool : d.chain_flange;
  KDL::JntArray q_init(n), q_out(n);
  KDL::ChainJntToJacSolver jac_solver(chain);
  KDL::Jacobian jac(n);
  // A candidate's joints wrapped towards the seed and into the limits, its pose error, and whether it
  // reached the target and lies within the limits.
  struct Candidate {
    Eigen::VectorXd q;
    double pos = 0.0, rot = 0.0;
    bool reached = false, inside = false;
  };
  const auto evaluate = [&](const Eigen::VectorXd& q_raw) {
    Candidate c;
    c.q = WrapIntoLimits(q_raw, q_seed, d.limits);
    PoseError(ToEigen(ChainPose(chain, c.q)), X_B_target, &c.pos, &c.rot);
    c.reached = c.pos <= options.position_tolerance_mm && c.rot <= options.rotation_tolerance_rad;
    c.inside = WithinLimits(model, m, c.q);
    return c;
  };
  {
    // A seed within a millimetre of the target (a path followed tick by tick: the twin's TCP-linear moves)
    // needs no global solver: Newton from the seed, the LMA solver only when that does not reach it.
    q_out.data = q_seed;
    const int steps = NewtonSteps(chain, jac_solver, jac, X_B_target, q_out, 8);
    if (steps >= 0) {
      const Candidate c = evaluate(q_out.data);
      if (c.reached && c.inside) {
        result.q = c.q;
        result.info = IkInfo{IkStatus::kSolved, 1, steps, c.pos, c.rot};
        return result;
      }
    }
  }
  // Weights: 1 mm of position counts like 0.01 rad of rotation (sqrt weights per KDL).
  Eigen::Matrix<double, 6, 1> L;
  L << 1.0, 1.0, 1.0, 100.0, 100.0, 100.0;
  KDL::ChainIkSolverPos_LMA solver(chain, L, 1e-3 * options.position_tolerance_mm, options.max_iterations, 1e-15);
  std::mt19937 rng(20261213u);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);

  double best_score = kInf;
  IkResult best;
  best.q = q_seed;
  best.info.status = IkStatus::kNotConverged;
  for (int attempt = 0; attempt <= options.max_retries; ++attempt) {
    Eigen::VectorXd seed = q_seed;
    if (attempt > 0) {
      for (int i = 0; i < n; ++i) {
        double v = q_seed[i] + options.retry_perturbation_rad * attempt / options.max_retries * 2.0 * unit(rng);
        if (std::isfinite(d.limits.lower[i])) v = std::clamp(v, d.limits.lower[i], d.limits.upper[i]);
        seed[i] = v;
      }
    }
    q_init.data = seed;
    solver.CartToJnt(q_init, target, q_out);
    // KDL's rotation error is computed through acos (noisy below ~1e-8 rad): finish with Newton steps.
    NewtonSteps(chain, jac_solver, jac, X_B_target, q_out, 4);
    const Candidate c = evaluate(q_out.data);
    // Prefer: reached and inside, then reached, then the smallest error.
    const double score = (c.reached && c.inside) ? -1.0 : c.reached ? 0.0 : c.pos + 100.0 * c.rot + 1.0;
    if (score < best_score) {
      best_score = score;
      best.q = c.q;
      best.info.attempts = attempt + 1;
      best.info.iterations = solver.lastNrOfIter;
      best.info.position_error_mm = c.pos;
      best.info.rotation_error_rad = c.rot;
      best.info.status = (c.reached && c.inside) ? IkStatus::kSolved
                         : c.reached             ? IkStatus::kOutsideLimits
                                                 : IkStatus::kNotConverged;
    }
    if (c.reached && c.inside) break;
  }
  return best;
}

IkResult PositionerIk(const CellModel& model, const Eigen::Vector3d& n_S, const Eigen::Vector2d& q_seed) {
  IkResult result;
  result.q = q_seed;
  result.info.attempts = 1;
  const MachineData& d = model.impl().get(Machine::kD500B);
  if (!n_S.allFinite() || n_S.norm() < 1e-12 || !q_seed.allFinite()) {
    result.info.status = IkStatus::kInvalidInput;
    return result;
  }
  // R_BS(q) = R_fixed[0] Rot(a0,q0) R_fixed[1] Rot(a1,q1) R_fixed[2]; want R_WB R_BS(q) n_S = z_W.
  const Eigen::Vector3d u = d.R_fixed[0].transpose() * d.X_WB.linear().transpose() * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d v = d.R_fixed[2] * n_S.normalized();
  const Eigen::Vector3d& a0 = d.a[0];
  const Eigen::Vector3d& a1 = d.a[1];
  const Eigen::Vector3d m = d.R_fixed[1].transpose() * a0;
  // m . Rot(a1,q1) v = a0 . u   ->   A cos q1 + B sin q1 + C = target
  const double A = m.dot(v) - m.dot(a1) * a1.dot(v);
  const double B = m.dot(a1.cross(v));
  const double C = m.dot(a1) * a1.dot(v);
  const double rhs = a0.dot(u) - C;
  const double R = std::hypot(A, B);
  std::vector<double> q1s;
  if (R < 1e-12) {
    q1s.push_back(q_seed[1]);  // n along the turntable axis: the turntable is free
  } else {
    const double c = std::clamp(rhs / R, -1.0, 1.0);
    const double phi = std::atan2(B, A);
    const double delta = std::acos(c);
    q1s.push_back(phi + delta);
    q1s.push_back(phi - delta);
  }
  const JointLimits& L = d.limits;
  double best_cost = kInf;
  for (double q1 : q1s) {
    q1 = std::isfinite(L.lower[1]) ? q1 : WrapTowards(q1, q_seed[1]);
    const Eigen::Vector3d w = d.R_fixed[1] * RotAxis(a1, q1) * v;
    const double q0 = std::atan2(a0.dot(w.cross(u)), w.dot(u) - a0.dot(w) * a0.dot(u));
    Eigen::Vector2d q(q0, q1);
    q = WrapIntoLimits(q, q_seed, L);
    const bool inside = WithinLimits(model, Machine::kD500B, q);
    const Eigen::Vector3d up = d.X_WB.linear() * d.R_fixed[0] * RotAxis(a0, q[0]) * d.R_fixed[1] * RotAxis(a1, q[1]) * v;
    const double err = AngleBetween(up, Eigen::Vector3d::UnitZ());
    const double cost = (q - q_seed).norm() + (inside ? 0.0 : 1e6) + (err > 1e-6 ? 1e9 : 0.0);
    if (cost < best_cost) {
      best_cost = cost;
      result.q = q;
      result.info.rotation_error_rad = err;
      result.info.status = err > 1e-6 ? IkStatus::kNotConverged
                           : inside   ? IkStatus::kSolved
                                      : IkStatus::kOutsideLimits;
    }
  }
  return result;
}

Eigen::Isometry3d CameraViewPose(const Eigen::Vector3d& p_W_target, double distance_mm, double depression_rad,
                                 double azimuth_rad) {
  ARCLOOP_THROW_UNLESS(distance_mm > 0, "camera view: distance_mm = ", distance_mm, " must be positive");
  ARCLOOP_THROW_UNLESS(std::abs(depression_rad) < kPi / 2, "camera view: depression ", depression_rad,
                       " rad must be within +-pi/2");
  // Unit vector from the target to the camera: horizontal at the azimuth, raised by the depression.
  const Eigen::Vector3d back(std::cos(depression_rad) * std::cos(azimuth_rad),
                             std::cos(depression_rad) * std::sin(azimuth_rad), std::sin(depression_rad));
  const Eigen::Vector3d z_C = -back;
  const Eigen::Vector3d x_C = Eigen::Vector3d::UnitZ().cross(z_C).normalized();  // horizontal
  const Eigen::Vector3d y_C = z_C.cross(x_C);
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear().col(0) = x_C;
  X.linear().col(1) = y_C;
  X.linear().col(2) = z_C;
  X.translation() = p_W_target + distance_mm * back;
  return X;
}

}  // namespace arcloop
