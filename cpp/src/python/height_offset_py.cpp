// arcloop.core.calibrate_height_offset: the base-layer height-offset calibration of
// arcloop/height/height_offset.h (the supervisor's build calls it once per build).
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

#include <string>

#include "arcloop/height/height_offset.h"
#include "bindings.h"

namespace py = pybind11;

ARCLOOP_PYBIND(height_offset) {
  using arcloop::HeightOffsetCalibration;
  py::class_<HeightOffsetCalibration>(m, "HeightOffsetCalibration",
                                      "Result of calibrate_height_offset (mm); ok = False: too few readings.")
      .def_readonly("ok", &HeightOffsetCalibration::ok)
      .def_readonly("offset_mm", &HeightOffsetCalibration::offset_mm, "median(measured - planned) (mm)")
      .def_readonly("spread_mm", &HeightOffsetCalibration::spread_mm, "1.4826 * MAD of the differences (mm)")
      .def_readonly("segments", &HeightOffsetCalibration::segments, "segments with both heights")
      .def("__repr__", [](const HeightOffsetCalibration& c) {
        return "HeightOffsetCalibration(ok=" + std::string(c.ok ? "True" : "False") +
               ", offset_mm=" + std::to_string(c.offset_mm) + ", spread_mm=" + std::to_string(c.spread_mm) +
               ", segments=" + std::to_string(c.segments) + ")";
      });
  m.def("calibrate_height_offset", &arcloop::CalibrateHeightOffset, py::arg("measured"), py::arg("planned"),
        py::arg("min_segments") = 3,
        "The height offset of the base layer from its per-segment measured and planned heights (mm, NaN = "
        "missing): median(measured - planned) over the segments with both, ok = False when fewer than "
        "min_segments. ValueError when the lengths differ.");
}
