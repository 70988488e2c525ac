// arcloop.core.Keys: the key builder of arcloop/bus/keys.h, the only one (Python imports it as
// arcloop.bus.keys.Keys). Immutable, compared and hashed by cell, picklable, like the frozen
// dataclass it replaced.
#include <pybind11/operators.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <functional>
#include <string>

#include "arcloop/bus/keys.h"
#include "bindings.h"

namespace py = pybind11;

ARCLOOP_PYBIND(keys) {
  using arcloop::Keys;
  py::class_<Keys>(m, "Keys", "Zenoh key expressions under arcloop/<cell> (arcloop/bus/keys.h).")
      .def(py::init<std::string>(), py::arg("cell"))
      .def_property_readonly("cell", &Keys::cell)
      .def_property_readonly("root", &Keys::Root, "arcloop/<cell>")
      .def("alive", &Keys::Alive, py::arg("who"), "arcloop/<cell>/alive/<who>")
      .def_property_readonly("daemon_alive", &Keys::DaemonAlive, "arcloop/<cell>/alive/daemon")
      .def_property_readonly("supervisor_alive", &Keys::SupervisorAlive, "arcloop/<cell>/alive/supervisor")
      .def_property_readonly("twin_alive", &Keys::TwinAlive, "arcloop/<cell>/alive/twin")
      .def_property_readonly("daemon_status", &Keys::DaemonStatus, "arcloop/<cell>/daemon/status (queryable)")
      .def_property_readonly("daemon_stats", &Keys::DaemonStats, "arcloop/<cell>/daemon/stats")
      .def_property_readonly("daemon_layer", &Keys::DaemonLayer, "arcloop/<cell>/daemon/layer (queryable)")
      .def_property_readonly("robot_state", &Keys::RobotState, "arcloop/<cell>/robot/state")
      .def_property_readonly("camera_frame", &Keys::CameraFrame, "arcloop/<cell>/camera/frame")
      .def_property_readonly("camera_preview", &Keys::CameraPreview,
                             "arcloop/<cell>/camera/preview (the daemon's every Nth frame: live view, recording)")
      .def_property_readonly("camera_control", &Keys::CameraControl,
                             "arcloop/<cell>/camera/control (the daemon's frame-rate request, JSON {\"fps\"})")
      .def_property_readonly("flame_observation", &Keys::FlameObservation, "arcloop/<cell>/flame/observation")
      .def("layer_heights", &Keys::LayerHeights, py::arg("layer"), "arcloop/<cell>/layer/<n>/heights")
      .def_property_readonly("layer_heights_all", &Keys::LayerHeightsAll, "arcloop/<cell>/layer/*/heights")
      .def(
          "layer_of_heights_key", [](const Keys& k, const std::string& key) { return k.LayerOfHeightsKey(key); },
          py::arg("key"), "n of arcloop/<cell>/layer/<n>/heights, None for any other key")
      .def_property_readonly("speed_plan", &Keys::SpeedPlan, "arcloop/<cell>/speed/plan (queryable)")
      .def_property_readonly("build_status", &Keys::BuildStatus, "arcloop/<cell>/build/status")
      .def_property_readonly("twin_state", &Keys::TwinState, "arcloop/<cell>/twin/state (queryable)")
      .def_property_readonly("twin_status", &Keys::TwinStatus, "arcloop/<cell>/twin/status (queryable)")
      .def(py::self == py::self)
      .def(py::self != py::self)
      .def("__hash__", [](const Keys& k) { return std::hash<std::string>()(k.cell()); })
      .def("__repr__", [](const Keys& k) { return "Keys(cell='" + k.cell() + "')"; })
      .def(py::pickle([](const Keys& k) { return py::make_tuple(k.cell()); },
                      [](const py::tuple& t) { return Keys(t[0].cast<std::string>()); }));
}
