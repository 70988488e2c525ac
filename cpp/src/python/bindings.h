#pragma once
// Each binding file registers its area of arcloop.core with ARCLOOP_PYBIND(name) { ... },
// so areas are added without touching a shared list. Areas are bound in name order.
#include <pybind11/pybind11.h>

#include <functional>
#include <map>
#include <string>

namespace arcloop::python {

using BindFunction = void (*)(pybind11::module_&);
std::map<std::string, BindFunction>& Registry();

struct Registrar {
  Registrar(const char* name, BindFunction f) { Registry()[name] = f; }
};

}  // namespace arcloop::python

#define ARCLOOP_PYBIND(name)                                                                  \
  static void ArcloopBind_##name(pybind11::module_& m);                                       \
  static const ::arcloop::python::Registrar arcloop_registrar_##name(#name, &ArcloopBind_##name); \
  static void ArcloopBind_##name(pybind11::module_& m)
