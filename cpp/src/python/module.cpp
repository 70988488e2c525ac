// arcloop.core: the C++ core's Python face. Areas register themselves (bindings.h);
// arcloop::InvalidArgument becomes ValueError.
#include <pybind11/pybind11.h>

#include "arcloop/util/throw.h"
#include "arcloop/util/version.h"
#include "bindings.h"

namespace py = pybind11;

namespace arcloop::python {
std::map<std::string, BindFunction>& Registry() {
  static std::map<std::string, BindFunction> registry;
  return registry;
}
}  // namespace arcloop::python

PYBIND11_MODULE(core, m) {
  m.doc() = "arcloop's C++ core: process model, planner, speed optimizer, kinematics, camera, flame tracker.";
  m.attr("__version__") = arcloop::Version();
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const arcloop::InvalidArgument& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });
  for (const auto& [name, bind] : arcloop::python::Registry()) bind(m);
}
