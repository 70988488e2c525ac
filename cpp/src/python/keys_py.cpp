// arcloop.core.Keys: the C++ key builders, so tests can check both sides agree.
#include <pybind11/pybind11.h>

#include "arcloop/bus/bus.h"
#include "bindings.h"

namespace py = pybind11;

ARCLOOP_PYBIND(keys) {
  py::class_<arcloop::Keys>(m, "Keys", "Key expressions under arcloop/<cell> (same as arcloop.bus.Keys).")
      .def(py::init<std::string>(), py::arg("cell"))
      .def_property_readonly("cell", &arcloop::Keys::cell)
      .def_property_readonly("root", &arcloop::Keys::Root)
      .def("alive", &arcloop::Keys::Alive, py::arg("who"))
      .def_property_readonly("daemon_status", &arcloop::Keys::DaemonStatus)
      .def_property_readonly("daemon_stats", &arcloop::Keys::DaemonStats)
      .def_property_readonly("robot_state", &arcloop::Keys::RobotState)
      .def_property_readonly("camera_frame", &arcloop::Keys::CameraFrame)
      .def_property_readonly("flame_observation", &arcloop::Keys::FlameObservation)
      .def("layer_heights", &arcloop::Keys::LayerHeights, py::arg("layer"))
      .def_property_readonly("speed_plan", &arcloop::Keys::SpeedPlan)
      .def_property_readonly("build_status", &arcloop::Keys::BuildStatus);
}
