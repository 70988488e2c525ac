// arcloop.core.SpeedHeightModel / SpeedHeightFit: the process model (arcloop/speed_height_model.h),
// vectorised over numpy arrays.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <sstream>

#include "arcloop/model/speed_height_model.h"
#include "bindings.h"

namespace py = pybind11;
using arcloop::SpeedHeightFit;
using arcloop::SpeedHeightModel;

namespace {
py::dict FitDict(const SpeedHeightFit& f) {
  py::dict d;
  d["a"] = f.model.a();
  d["b"] = f.model.b();
  d["a_stderr"] = f.a_stderr;
  d["b_stderr"] = f.b_stderr;
  d["r2"] = f.r2;
  d["residual_std"] = f.residual_std;
  d["n_used"] = f.n_used;
  d["outliers"] = f.outliers;
  d["used"] = f.used;
  d["iterations"] = f.iterations;
  return d;
}
}  // namespace

ARCLOOP_PYBIND(model) {
  py::class_<SpeedHeightModel>(m, "SpeedHeightModel",
                               "Process model at a fixed feed rate: dh = exp(b) * v**a (ln dh = a ln v + b, a < 0).\n"
                               "v: torch speed (mm/s), dh: bead height / layer increment (mm).")
      .def(py::init<double, double>(), py::arg("a"), py::arg("b"))
      .def_property_readonly("a", &SpeedHeightModel::a)
      .def_property_readonly("b", &SpeedHeightModel::b)
      .def(
          "height",
          [](const SpeedHeightModel& self, py::object v) {
            return py::vectorize([&self](double x) { return self.height(x); })(v);
          },
          py::arg("v"), "Bead height (mm) at torch speed v (mm/s); float or numpy array (NaN where v <= 0).")
      .def(
          "speed",
          [](const SpeedHeightModel& self, py::object dh) {
            return py::vectorize([&self](double x) { return self.speed(x); })(dh);
          },
          py::arg("dh"), "Torch speed (mm/s) giving bead height dh (mm); float or numpy array (NaN where dh <= 0).")
      .def(
          "height_derivative",
          [](const SpeedHeightModel& self, py::object v) {
            return py::vectorize([&self](double x) { return self.height_derivative(x); })(v);
          },
          py::arg("v"), "d height / d v (mm per mm/s) at v (mm/s).")
      .def(
          "height_bounds",
          [](const SpeedHeightModel& self, double v_min, double v_max) {
            const Eigen::Vector2d b = self.HeightBounds(v_min, v_max);
            return py::make_tuple(b[0], b[1]);
          },
          py::arg("v_min"), py::arg("v_max"),
          "(dh_min, dh_max) in mm implied by the speed range [v_min, v_max] (mm/s).")
      .def_static(
          "fit",
          [](const Eigen::VectorXd& v, const Eigen::VectorXd& dh, bool robust, double outlier_threshold) {
            arcloop::SpeedHeightFitOptions o;
            o.robust = robust;
            o.outlier_threshold = outlier_threshold;
            return arcloop::FitSpeedHeight(v, dh, o);
          },
          py::arg("v"), py::arg("dh"), py::arg("robust") = true, py::arg("outlier_threshold") = 3.5,
          "Fits calibration pairs (v mm/s, dh mm). Robust by default: repeated-median start, rejection of\n"
          "points beyond outlier_threshold robust sigmas, least squares on the rest. Returns SpeedHeightFit.")
      .def_static(
          "fit_ols",
          [](const Eigen::VectorXd& v, const Eigen::VectorXd& dh, std::vector<int> subset) {
            return arcloop::FitSpeedHeightOls(v, dh, subset);
          },
          py::arg("v"), py::arg("dh"), py::arg("subset") = std::vector<int>{},
          "Ordinary least squares on the 0-based row indices `subset` (empty: all rows).")
      .def("__repr__", [](const SpeedHeightModel& s) {
        std::ostringstream os;
        os.precision(6);
        os << "SpeedHeightModel(a=" << s.a() << ", b=" << s.b() << ")";
        return os.str();
      });

  py::class_<SpeedHeightFit>(m, "SpeedHeightFit", "A fitted SpeedHeightModel with statistics (log space).")
      .def_readonly("model", &SpeedHeightFit::model)
      .def_property_readonly("a", [](const SpeedHeightFit& f) { return f.model.a(); })
      .def_property_readonly("b", [](const SpeedHeightFit& f) { return f.model.b(); })
      .def_readonly("a_stderr", &SpeedHeightFit::a_stderr)
      .def_readonly("b_stderr", &SpeedHeightFit::b_stderr)
      .def_readonly("r2", &SpeedHeightFit::r2)
      .def_readonly("residual_std", &SpeedHeightFit::residual_std)
      .def_readonly("n_used", &SpeedHeightFit::n_used)
      .def_readonly("outliers", &SpeedHeightFit::outliers)
      .def_readonly("used", &SpeedHeightFit::used)
      .def_readonly("iterations", &SpeedHeightFit::iterations)
      .def("to_dict", &FitDict, "The fit as a plain dict (JSON-ready).");
}
