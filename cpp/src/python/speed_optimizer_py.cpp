// arcloop.core.solve_speed_profile: the speed-profile optimizer (speed_optimizer.h) for Python.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <chrono>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "arcloop/optimizer/speed_optimizer.h"
#include "arcloop/optimizer/tridiagonal_box_qp.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

namespace arcloop {
namespace {

using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// obj as a float64 array (any shape); ValueError naming `name` if it is not numeric.
DoubleArray AsArray(const py::handle& obj, const char* name) {
  DoubleArray arr = DoubleArray::ensure(obj);
  if (!arr) {
    PyErr_Clear();
    ARCLOOP_THROW_UNLESS(false, name, " must be a number or an array of numbers, got ",
                         std::string(py::str(py::type::of(obj).attr("__name__"))));
  }
  return arr;
}

// A 1-D array of length n (n < 0: any non-zero length), or a scalar broadcast to n when allowed.
Eigen::VectorXd ToVector(const py::handle& obj, const char* name, Eigen::Index n, bool scalar_ok) {
  DoubleArray arr = AsArray(obj, name);
  if (arr.ndim() == 0 && scalar_ok && n > 0) return Eigen::VectorXd::Constant(n, *arr.data());
  ARCLOOP_THROW_UNLESS(arr.ndim() == 1, name, " must be ", scalar_ok ? "a number or " : "",
                       "a 1-D array, got an array of ", arr.ndim(), " dimensions");
  ARCLOOP_THROW_UNLESS(arr.size() > 0, name, " is empty");
  if (n >= 0)
    ARCLOOP_THROW_UNLESS(arr.size() == n, name, " has length ", arr.size(), ", expected ", n,
                         " (the length of dh_target)");
  return Eigen::Map<const Eigen::VectorXd>(arr.data(), arr.size());
}

void ThrowIfBad(const SpeedProblemCheck& c) {
  if (c.ok()) return;
  std::ostringstream os;
  os << c.argument;
  if (c.index >= 0) os << "[" << c.index << "]";
  os << " " << c.message << " (got " << c.value << ")";
  throw InvalidArgument(os.str());
}

SpeedSolverKind ParseSolver(const std::string& s) {
  if (s == "active_set") return SpeedSolverKind::kActiveSet;
  if (s == "nlopt" || s == "nlopt_lbfgs") return SpeedSolverKind::kNloptLbfgs;
  if (s == "nlopt_tnewton") return SpeedSolverKind::kNloptTnewton;
  if (s == "nlopt_slsqp") return SpeedSolverKind::kNloptSlsqp;
  if (s == "nlopt_mma") return SpeedSolverKind::kNloptMma;
  throw InvalidArgument("solver must be one of active_set, nlopt (= nlopt_lbfgs), nlopt_tnewton, nlopt_slsqp, "
                        "nlopt_mma; got '" + s + "'");
}

// What Python sees: numpy arrays and plain numbers.
struct SpeedProfileResult {
  Eigen::VectorXd v;
  double objective{0.0};
  double kkt_residual{0.0};
  int iterations{0};
  int qp_iterations{0};
  int bound_changes{0};
  int interior_point_iterations{0};
  int function_evaluations{0};
  int hessian_fallbacks{0};
  double solve_time{0.0};
  std::vector<std::int64_t> active_lower, active_upper;
  bool converged{false};
  std::string status;
};

SpeedProfileResult SolveSpeedProfilePy(const py::object& dh_target, double a, double b, const py::object& v_min,
                                       const py::object& v_max, double beta, const py::object& v0, double alpha,
                                       const py::object& v_prev, const py::object& weights,
                                       const std::string& solver, double kkt_tolerance, int max_iterations) {
  const Eigen::VectorXd dh = ToVector(dh_target, "dh_target", -1, false);
  const Eigen::Index n = dh.size();
  SpeedOptimizerSettings settings;
  settings.solver = ParseSolver(solver);
  ARCLOOP_THROW_UNLESS(std::isfinite(kkt_tolerance) && kkt_tolerance > 0.0,
                       "kkt_tolerance must be > 0, got ", kkt_tolerance);
  ARCLOOP_THROW_UNLESS(max_iterations >= 1, "max_iterations must be >= 1, got ", max_iterations);
  settings.kkt_tolerance = kkt_tolerance;
  settings.kkt_tolerance_inaccurate = std::max(settings.kkt_tolerance_inaccurate, kkt_tolerance);
  settings.max_iterations = max_iterations;

  SpeedProblem problem(static_cast<int>(n));
  problem.dh_target = dh;
  problem.a = a;
  problem.b = b;
  problem.beta = beta;
  problem.alpha = alpha;
  problem.v_min = ToVector(v_min, "v_min", n, true);
  problem.v_max = ToVector(v_max, "v_max", n, true);
  if (!weights.is_none()) problem.weights = ToVector(weights, "weights", n, false);
  if (!v_prev.is_none()) problem.v_prev = ToVector(v_prev, "v_prev", n, false);
  ARCLOOP_THROW_UNLESS(!(alpha > 0.0 && v_prev.is_none()), "v_prev is required when alpha > 0 (alpha = ", alpha,
                       ")");
  ThrowIfBad(CheckSpeedProblem(problem));
  Eigen::VectorXd start(n);
  if (v0.is_none()) {
    DefaultInitialSpeeds(problem, start);
  } else {
    start = ToVector(v0, "v0", n, true);
    ThrowIfBad(CheckInitialSpeeds(problem, start));
  }

  SpeedOptimizer optimizer(static_cast<int>(n), settings);
  SpeedSolution solution(static_cast<int>(n));
  {
    py::gil_scoped_release release;
    optimizer.Solve(problem, start, &solution);
  }
  SpeedProfileResult r;
  r.v = solution.v;
  const SpeedSolveInfo& info = solution.info;
  r.objective = info.objective;
  r.kkt_residual = info.kkt_residual;
  r.iterations = info.iterations;
  r.qp_iterations = info.qp_iterations;
  r.bound_changes = info.bound_changes;
  r.interior_point_iterations = info.interior_point_iterations;
  r.function_evaluations = info.function_evaluations;
  r.hessian_fallbacks = info.hessian_fallbacks;
  r.solve_time = info.solve_time;
  r.converged = solution.converged();
  r.status = ToString(info.status);
  for (Eigen::Index k = 0; k < n; ++k) {
    if (solution.active[k] < 0) r.active_lower.push_back(k);
    if (solution.active[k] > 0) r.active_upper.push_back(k);
  }
  return r;
}

py::array_t<std::int64_t> IndexArray(const std::vector<std::int64_t>& idx) {
  py::array_t<std::int64_t> out(static_cast<py::ssize_t>(idx.size()));
  std::copy(idx.begin(), idx.end(), out.mutable_data());
  return out;
}

}  // namespace
}  // namespace arcloop

ARCLOOP_PYBIND(speed_optimizer) {
  using arcloop::SpeedProfileResult;
  py::class_<SpeedProfileResult>(m, "SpeedProfileResult",
                                 "Answer of solve_speed_profile: speeds within the bounds and a certificate.")
      .def_property_readonly(
          "v", [](const SpeedProfileResult& r) { return Eigen::VectorXd(r.v); }, "speeds per segment [mm/s]")
      .def_readonly("objective", &SpeedProfileResult::objective,
                    "||W^(1/2)(dh - f(v))||^2 + beta ||D v||^2 + alpha ||v - v_prev||^2 at v")
      .def_readonly("kkt_residual", &SpeedProfileResult::kkt_residual,
                    "max_k |clip(v - grad F, v_min, v_max) - v|_k at v (0 at a KKT point)")
      .def_readonly("iterations", &SpeedProfileResult::iterations,
                    "outer (Newton) iterations; NLopt: objective evaluations")
      .def_readonly("qp_iterations", &SpeedProfileResult::qp_iterations, "active-set iterations over all QPs")
      .def_readonly("bound_changes", &SpeedProfileResult::bound_changes, "active-set changes over all QPs")
      .def_readonly("interior_point_iterations", &SpeedProfileResult::interior_point_iterations,
                    "interior-point iterations of the QP crossover (0 when not needed)")
      .def_readonly("function_evaluations", &SpeedProfileResult::function_evaluations)
      .def_readonly("hessian_fallbacks", &SpeedProfileResult::hessian_fallbacks,
                    "QPs re-solved with the Gauss-Newton curvature")
      .def_readonly("solve_time", &SpeedProfileResult::solve_time, "time spent in the C++ solve [s]")
      .def_property_readonly(
          "active_lower", [](const SpeedProfileResult& r) { return arcloop::IndexArray(r.active_lower); },
          "indices k with v[k] == v_min[k]")
      .def_property_readonly(
          "active_upper", [](const SpeedProfileResult& r) { return arcloop::IndexArray(r.active_upper); },
          "indices k with v[k] == v_max[k]")
      .def_readonly("converged", &SpeedProfileResult::converged, "True when status == 'solved'")
      .def_readonly("status", &SpeedProfileResult::status,
                    "solved | solved_inaccurate | max_iterations | line_search_failed | numerical_error")
      .def("__repr__", [](const SpeedProfileResult& r) {
        std::ostringstream os;
        os << "SpeedProfileResult(n=" << r.v.size() << ", status='" << r.status << "', objective=" << r.objective
           << ", kkt_residual=" << r.kkt_residual << ", iterations=" << r.iterations
           << ", active_lower=" << r.active_lower.size() << ", active_upper=" << r.active_upper.size() << ")";
        return os.str();
      });

  const arcloop::SpeedOptimizerSettings defaults;
  m.def("solve_speed_profile", &arcloop::SolveSpeedProfilePy, py::arg("dh_target"), py::arg("a"), py::arg("b"),
        py::arg("v_min"), py::arg("v_max"), py::arg("beta"), py::arg("v0") = py::none(),
        py::arg("alpha") = 0.0, py::arg("v_prev") = py::none(), py::arg("weights") = py::none(),
        py::arg("solver") = "active_set", py::arg("kkt_tolerance") = defaults.kkt_tolerance,
        py::arg("max_iterations") = defaults.max_iterations,
        R"doc(Speed profile of one layer (docs/process.md, control law):

  minimise ||W^(1/2)(dh_target - exp(b) v^a)||^2 + beta ||D v||^2 + alpha ||v - v_prev||^2
  subject to v_min <= v <= v_max

dh_target: target height increment per segment [mm] (1-D array); a (< 0), b: process model
ln dh = a ln v + b; v_min, v_max: bounds [mm/s], numbers or arrays; beta >= 0: smoothness weight;
v0: initial speeds [mm/s] (default: the closed-form inverse clipped into the bounds); alpha >= 0 with
v_prev [mm/s]: pull towards reference speeds; weights >= 0 per segment (0: no measurement);
solver: 'active_set' (default; Newton SQP + tridiagonal active-set QP) or an NLopt reference:
'nlopt' (LD_LBFGS), 'nlopt_tnewton', 'nlopt_slsqp', 'nlopt_mma'.
Returns a SpeedProfileResult; v is always within the bounds, converged says whether the KKT residual
reached kkt_tolerance. Raises ValueError naming the argument for non-finite, empty or mismatched input,
v_min >= v_max, non-positive speeds, a >= 0, negative beta/alpha/weights.)doc");

  m.def(
      "solve_tridiagonal_box_qp",
      [](const Eigen::VectorXd& diag, const Eigen::VectorXd& off_diag, const Eigen::VectorXd& linear,
         const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, int max_iterations) {
        const Eigen::Index n = diag.size();
        ARCLOOP_THROW_UNLESS(n >= 1, "diag is empty");
        ARCLOOP_THROW_UNLESS(off_diag.size() == std::max<Eigen::Index>(n - 1, 0) || (n == 1),
                             "off_diag must have length n - 1 = ", n - 1, ", got ", off_diag.size());
        ARCLOOP_THROW_UNLESS(linear.size() == n, "linear must have length ", n, ", got ", linear.size());
        ARCLOOP_THROW_UNLESS(lower.size() == n, "lower must have length ", n, ", got ", lower.size());
        ARCLOOP_THROW_UNLESS(upper.size() == n, "upper must have length ", n, ", got ", upper.size());
        ARCLOOP_THROW_UNLESS((lower.array() <= upper.array()).all(), "lower must be <= upper");
        ARCLOOP_THROW_UNLESS(max_iterations >= 1, "max_iterations must be >= 1");
        Eigen::VectorXd off = off_diag.size() > 0 ? off_diag : Eigen::VectorXd::Zero(1);
        arcloop::TridiagonalBoxQp qp(static_cast<int>(n));
        Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1> state = Eigen::Matrix<std::int8_t, Eigen::Dynamic, 1>::Zero(n);
        Eigen::VectorXd p(n);
        arcloop::TridiagonalBoxQp::Result res;
        double seconds = 0.0;
        {
          py::gil_scoped_release release;
          const auto t0 = std::chrono::steady_clock::now();
          res = qp.Solve(diag, off, linear, lower, upper, max_iterations, state, p);
          seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        }
        py::dict out;
        out["p"] = p;
        out["converged"] = res.converged;
        out["iterations"] = res.iterations;
        out["interior_point_iterations"] = res.interior_point_iterations;
        out["solve_time"] = seconds;
        return out;
      },
      py::arg("diag"), py::arg("off_diag"), py::arg("linear"), py::arg("lower"), py::arg("upper"),
      py::arg("max_iterations") = 200,
      "min_p linear.p + 1/2 p.H.p subject to lower <= p <= upper, H = tridiag(off_diag, diag, off_diag)\n"
      "(an M-matrix: diag > 0, off_diag <= 0, diagonally dominant), by the optimizer's active-set QP.\n"
      "Returns {'p', 'converged', 'iterations', 'interior_point_iterations', 'solve_time' [s]}.");
}
