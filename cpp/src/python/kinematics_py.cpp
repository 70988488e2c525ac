// arcloop.core kinematics (arcloop/kinematics.h): CellModel, forward/inverse kinematics of the
// MA2010 (torch), MA1440 (camera) and D500B (table), pulses. Poses are 4x4 numpy arrays in mm,
// joints in rad; a (K, n) joint array gives (K, 4, 4) poses.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>

#include "arcloop/kinematics/kinematics.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;
using namespace arcloop;

namespace {

Machine AsMachine(const py::handle& h) {
  if (py::isinstance<py::str>(h)) {
    const std::string s = h.cast<std::string>();
    if (s == "ma2010") return Machine::kMA2010;
    if (s == "ma1440") return Machine::kMA1440;
    if (s == "d500b") return Machine::kD500B;
    ARCLOOP_THROW_UNLESS(false, "unknown machine '", s, "' (expected ma2010, ma1440 or d500b)");
  }
  return h.cast<Machine>();
}

ToolFrame AsFrame(const py::handle& h) {
  if (py::isinstance<py::str>(h)) {
    const std::string s = h.cast<std::string>();
    if (s == "tool") return ToolFrame::kTool;
    if (s == "flange") return ToolFrame::kFlange;
    ARCLOOP_THROW_UNLESS(false, "unknown frame '", s, "' (expected tool or flange)");
  }
  return h.cast<ToolFrame>();
}

// Geodesic in SE(3) x R3 as the emulator's MOVL needs it: position linear, rotation slerp (the shorter
// way), s in [0, 1] from X0 to X1.
Eigen::Matrix4d InterpolatePose(const Eigen::Matrix4d& X0, const Eigen::Matrix4d& X1, double s) {
  const Eigen::Quaterniond q0(Eigen::Matrix3d(X0.topLeftCorner<3, 3>()));
  const Eigen::Quaterniond q1(Eigen::Matrix3d(X1.topLeftCorner<3, 3>()));
  Eigen::Matrix4d X = Eigen::Matrix4d::Identity();
  X.topLeftCorner<3, 3>() = q0.slerp(s, q1).toRotationMatrix();
  X.topRightCorner<3, 1>() = X0.topRightCorner<3, 1>() + s * (X1.topRightCorner<3, 1>() - X0.topRightCorner<3, 1>());
  return X;
}

Eigen::Isometry3d AsPose(const Eigen::Matrix4d& M) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = M.topLeftCorner<3, 3>();
  X.translation() = M.topRightCorner<3, 1>();
  return X;
}

py::dict InfoDict(const IkInfo& i) {
  py::dict d;
  d["status"] = std::string(IkStatusName(i.status));
  d["attempts"] = i.attempts;
  d["iterations"] = i.iterations;
  d["position_error_mm"] = i.position_error_mm;
  d["rotation_error_rad"] = i.rotation_error_rad;
  return d;
}

// Applies f(q row) -> 4x4 to q of shape (n,) or (K, n).
template <typename F>
py::array_t<double> PosesOf(py::array_t<double, py::array::c_style | py::array::forcecast> q, int n, F f) {
  ARCLOOP_THROW_UNLESS(q.ndim() == 1 || q.ndim() == 2, "q must have shape (n,) or (K, n)");
  const py::ssize_t cols = q.shape(q.ndim() - 1);
  ARCLOOP_THROW_UNLESS(cols == n, "q has ", cols, " joint values per row, expected ", n);
  const py::ssize_t K = q.ndim() == 1 ? 1 : q.shape(0);
  py::array_t<double> out(q.ndim() == 1 ? std::vector<py::ssize_t>{4, 4} : std::vector<py::ssize_t>{K, 4, 4});
  auto* dst = out.mutable_data();
  const double* src = q.data();
  Eigen::VectorXd row(n);
  for (py::ssize_t k = 0; k < K; ++k) {
    for (int j = 0; j < n; ++j) row[j] = src[k * n + j];
    const Eigen::Matrix4d M = f(row).matrix();
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) dst[k * 16 + r * 4 + c] = M(r, c);
  }
  return out;
}

}  // namespace

ARCLOOP_PYBIND(kinematics) {
  py::enum_<Machine>(m, "Machine", "The machines of the cell (functions also accept 'ma2010', 'ma1440', 'd500b').")
      .value("MA2010", Machine::kMA2010)
      .value("MA1440", Machine::kMA1440)
      .value("D500B", Machine::kD500B);
  py::enum_<ToolFrame>(m, "ToolFrame", "FLANGE or TOOL (torch TCP / camera / table); also 'flange' / 'tool'.")
      .value("FLANGE", ToolFrame::kFlange)
      .value("TOOL", ToolFrame::kTool);

  py::class_<CellModel>(m, "CellModel", "The cell's kinematics loaded from a URDF (immutable). World = MA2010 base.")
      .def_static(
          "from_urdf_file", [](const std::string& path) { return CellModel::FromUrdfFile(path); }, py::arg("path"))
      .def_static(
          "from_urdf_string",
          [](const std::string& xml, const std::string& source) { return CellModel::FromUrdfString(xml, source); },
          py::arg("xml"), py::arg("source") = "<urdf>")
      .def("has", [](const CellModel& c, py::object mm) { return c.has(AsMachine(mm)); }, py::arg("machine"))
      .def("num_joints", [](const CellModel& c, py::object mm) { return c.num_joints(AsMachine(mm)); },
           py::arg("machine"))
      .def("joint_names", [](const CellModel& c, py::object mm) { return c.joint_names(AsMachine(mm)); },
           py::arg("machine"))
      .def(
          "limits",
          [](const CellModel& c, py::object mm) {
            const JointLimits& L = c.limits(AsMachine(mm));
            py::dict d;
            d["lower"] = L.lower;
            d["upper"] = L.upper;
            d["velocity"] = L.velocity;
            return d;
          },
          py::arg("machine"), "{'lower', 'upper' (rad, +-inf for continuous), 'velocity' (rad/s)} from the URDF.")
      .def("pulses_per_degree", [](const CellModel& c, py::object mm) { return c.pulses_per_degree(AsMachine(mm)); },
           py::arg("machine"))
      .def("X_WB", [](const CellModel& c, py::object mm) { return Eigen::Matrix4d(c.X_WB(AsMachine(mm)).matrix()); },
           py::arg("machine"), "Pose of the machine base in the world (4x4, mm).")
      .def("X_FTool",
           [](const CellModel& c, py::object mm) { return Eigen::Matrix4d(c.X_FTool(AsMachine(mm)).matrix()); },
           py::arg("machine"), "Fixed pose of the tool frame in the flange frame (4x4, mm).")
      .def_property_readonly("source", &CellModel::source);

  m.def(
      "forward_kinematics",
      [](const CellModel& c, py::object mm, py::array_t<double, py::array::c_style | py::array::forcecast> q,
         py::object frame) {
        const Machine mach = AsMachine(mm);
        const ToolFrame f = AsFrame(frame);
        return PosesOf(q, c.num_joints(mach),
                       [&](const Eigen::VectorXd& row) { return ForwardKinematics(c, mach, row, f); });
      },
      py::arg("model"), py::arg("machine"), py::arg("q"), py::arg("frame") = "tool",
      "X_W<frame>(q): 4x4 pose in the world (mm) for q (rad) of shape (n,), or (K,4,4) for (K,n).");
  m.def(
      "forward_kinematics_in_base",
      [](const CellModel& c, py::object mm, py::array_t<double, py::array::c_style | py::array::forcecast> q,
         py::object frame) {
        const Machine mach = AsMachine(mm);
        const ToolFrame f = AsFrame(frame);
        return PosesOf(q, c.num_joints(mach),
                       [&](const Eigen::VectorXd& row) { return ForwardKinematicsInBase(c, mach, row, f); });
      },
      py::arg("model"), py::arg("machine"), py::arg("q"), py::arg("frame") = "tool",
      "X_B<frame>(q) in the machine's base frame (mm).");
  m.def(
      "interpolate_pose", &InterpolatePose,
      py::arg("X0"), py::arg("X1"), py::arg("s"),
      "The pose a fraction s (0..1) from X0 to X1 (4x4, mm): translation linear, rotation by slerp.");
  m.def(
      "tcp_linear_joints",
      [](const CellModel& c, const Eigen::Matrix4d& X0, const Eigen::Matrix4d& X1, double s,
         const Eigen::VectorXd& station_q, bool coordinated, const Eigen::VectorXd& q_seed) -> py::object {
        // one tick of a MOVL: the torch a fraction s along the move (in the table frame when coordinated,
        // the table at station_q), the MA2010's joints by one IK attempt from the previous tick's
        Eigen::Matrix4d X_W = InterpolatePose(X0, X1, s);
        if (coordinated && c.has(Machine::kD500B))
          X_W = ForwardKinematics(c, Machine::kD500B, station_q, ToolFrame::kTool).matrix() * X_W;
        IkOptions o;
        o.max_retries = 0;
        const IkResult r = InverseKinematics(c, Machine::kMA2010, AsPose(X_W), q_seed, o);
        if (!r.ok()) return py::none();
        return py::cast(r.q);
      },
      py::arg("model"), py::arg("X0"), py::arg("X1"), py::arg("s"), py::arg("station_q"), py::arg("coordinated"),
      py::arg("q_seed"),
      "MA2010 joints (rad) with the torch TCP a fraction s along the straight move X0 -> X1 (4x4, mm; in the D500B "
      "table frame when coordinated, the table at station_q), by one IK attempt seeded at q_seed; None where it "
      "fails. interpolate_pose, forward_kinematics and inverse_kinematics(max_retries=0) in one call.");
  m.def(
      "default_pulses_per_degree", [](py::object mm) { return DefaultPulsesPerDegree(AsMachine(mm)); },
      py::arg("machine"), "The DX200 pulses-per-degree table of a machine (one value per joint).");
  m.def(
      "within_limits",
      [](const CellModel& c, py::object mm, const Eigen::VectorXd& q, double tol) {
        return WithinLimits(c, AsMachine(mm), q, tol);
      },
      py::arg("model"), py::arg("machine"), py::arg("q"), py::arg("tol") = 1e-9);
  m.def(
      "joints_to_pulses",
      [](const CellModel& c, py::object mm, const Eigen::MatrixXd& q) {
        const Machine mach = AsMachine(mm);
        const int n = c.num_joints(mach);
        const bool row = q.cols() == 1 && q.rows() == n;  // a 1-D array arrives as a column
        const Eigen::MatrixXd Q = row ? Eigen::MatrixXd(q.transpose()) : q;
        ARCLOOP_THROW_UNLESS(Q.cols() == n, "q has ", Q.cols(), " joint values per row, expected ", n);
        Eigen::MatrixXi out(Q.rows(), n);
        for (Eigen::Index k = 0; k < Q.rows(); ++k) out.row(k) = JointsToPulses(c, mach, Q.row(k).transpose()).transpose();
        return row ? py::cast(Eigen::VectorXi(out.row(0).transpose())) : py::cast(out);
      },
      py::arg("model"), py::arg("machine"), py::arg("q"), "DX200 pulses (int, rounded) of joints q (rad), (n,) or (K,n).");
  m.def(
      "pulses_to_joints",
      [](const CellModel& c, py::object mm, const Eigen::MatrixXi& p) {
        const Machine mach = AsMachine(mm);
        const int n = c.num_joints(mach);
        const bool row = p.cols() == 1 && p.rows() == n;
        const Eigen::MatrixXi P = row ? Eigen::MatrixXi(p.transpose()) : p;
        ARCLOOP_THROW_UNLESS(P.cols() == n, "pulses have ", P.cols(), " values per row, expected ", n);
        Eigen::MatrixXd out(P.rows(), n);
        for (Eigen::Index k = 0; k < P.rows(); ++k) out.row(k) = PulsesToJoints(c, mach, P.row(k).transpose()).transpose();
        return row ? py::cast(Eigen::VectorXd(out.row(0).transpose())) : py::cast(out);
      },
      py::arg("model"), py::arg("machine"), py::arg("pulses"), "Joints (rad) of DX200 pulses, (n,) or (K,n).");
  m.def(
      "inverse_kinematics",
      [](const CellModel& c, py::object mm, const Eigen::Matrix4d& X_W_target, const Eigen::VectorXd& q_seed,
         double position_tolerance_mm, double rotation_tolerance_rad, int max_retries, py::object frame) {
        IkOptions o;
        o.position_tolerance_mm = position_tolerance_mm;
        o.rotation_tolerance_rad = rotation_tolerance_rad;
        o.max_retries = max_retries;
        const IkResult r = InverseKinematics(c, AsMachine(mm), AsPose(X_W_target), q_seed, o, AsFrame(frame));
        return py::make_tuple(r.q, InfoDict(r.info));
      },
      py::arg("model"), py::arg("machine"), py::arg("X_W_target"), py::arg("q_seed"),
      py::arg("position_tolerance_mm") = IkOptions{}.position_tolerance_mm,
      py::arg("rotation_tolerance_rad") = IkOptions{}.rotation_tolerance_rad,
      py::arg("max_retries") = IkOptions{}.max_retries, py::arg("frame") = "tool",
      "Robot IK for a 4x4 world pose (mm) seeded from q_seed (rad): returns (q, info) with info['status'] one of\n"
      "solved, outside_limits, not_converged, invalid_input.");
  m.def(
      "inverse_kinematics_path",
      [](const CellModel& c, py::object mm, py::array_t<double, py::array::c_style | py::array::forcecast> X,
         const Eigen::VectorXd& q_seed, double position_tolerance_mm, int max_retries) {
        const Machine mach = AsMachine(mm);
        ARCLOOP_THROW_UNLESS(X.ndim() == 3 && X.shape(1) == 4 && X.shape(2) == 4, "poses must have shape (K, 4, 4)");
        const int n = c.num_joints(mach);
        ARCLOOP_THROW_UNLESS(q_seed.size() == n, "q_seed has ", q_seed.size(), " values, expected ", n);
        const py::ssize_t K = X.shape(0);
        IkOptions o;
        o.position_tolerance_mm = position_tolerance_mm;
        o.max_retries = max_retries;
        Eigen::MatrixXd q(K, n);
        py::array_t<int> status(K);
        Eigen::VectorXd pos(K), rot(K);
        Eigen::VectorXi attempts(K);
        Eigen::VectorXd seed = q_seed;
        const double* src = X.data();
        {
          py::gil_scoped_release release;
          for (py::ssize_t k = 0; k < K; ++k) {
            Eigen::Matrix4d M;
            for (int r = 0; r < 4; ++r)
              for (int cc = 0; cc < 4; ++cc) M(r, cc) = src[k * 16 + r * 4 + cc];
            const IkResult res = InverseKinematics(c, mach, AsPose(M), seed, o);
            q.row(k) = res.q.transpose();
            status.mutable_at(k) = static_cast<int>(res.info.status);
            pos[k] = res.info.position_error_mm;
            rot[k] = res.info.rotation_error_rad;
            attempts[k] = res.info.attempts;
            if (res.info.status == IkStatus::kSolved) seed = res.q;
          }
        }
        py::dict d;
        d["q"] = q;
        d["status"] = status;
        d["position_error_mm"] = pos;
        d["rotation_error_rad"] = rot;
        d["attempts"] = attempts;
        return d;
      },
      py::arg("model"), py::arg("machine"), py::arg("X_W_targets"), py::arg("q_seed"),
      py::arg("position_tolerance_mm") = IkOptions{}.position_tolerance_mm,
      py::arg("max_retries") = IkOptions{}.max_retries,
      "IK along a path of (K,4,4) world poses, each seeded from the previous solution. Returns a dict of\n"
      "arrays: q (K,n), status (K; 0 solved, 1 outside_limits, 2 not_converged, 3 invalid_input),\n"
      "position_error_mm, rotation_error_rad, attempts.");
  m.def(
      "positioner_ik",
      [](const CellModel& c, const Eigen::Vector3d& n_S, const Eigen::Vector2d& q_seed) {
        const IkResult r = PositionerIk(c, n_S, q_seed);
        return py::make_tuple(Eigen::VectorXd(r.q), InfoDict(r.info));
      },
      py::arg("model"), py::arg("n_S"), py::arg("q_seed"),
      "D500B joints turning the table-frame direction n_S straight up (+z world), nearest to q_seed:\n"
      "(q, info); info['rotation_error_rad'] is the angle left between the direction and +z.");
  m.def(
      "camera_view_pose",
      [](const Eigen::Vector3d& p_W_target, double distance_mm, double depression_rad, double azimuth_rad) {
        return Eigen::Matrix4d(CameraViewPose(p_W_target, distance_mm, depression_rad, azimuth_rad).matrix());
      },
      py::arg("p_W_target"), py::arg("distance_mm"), py::arg("depression_rad"), py::arg("azimuth_rad"),
      "4x4 camera pose X_WC looking at p_W_target (mm) from distance_mm, optical axis depression_rad below\n"
      "the horizontal, from the horizontal direction azimuth_rad (target -> camera); image x horizontal.");
}
