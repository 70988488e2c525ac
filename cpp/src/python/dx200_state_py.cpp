// arcloop.core.Dx200State, decode_dx200_state(bytes), encode_dx200_state(state): the state packet
// as the C++ daemon reads it, so Python tests can check both sides agree byte for byte.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

#include <string>

#include "arcloop/dx200/dx200_state.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

ARCLOOP_PYBIND(dx200_state) {
  using arcloop::Dx200State;
  py::class_<Dx200State>(m, "Dx200State",
                         "One DX200 state packet (34 LE int32). Joints in pulses and 0.0001 deg; clock in "
                         "controller ticks; job_line with NOP = 0.")
      .def(py::init<>())
      .def_readwrite("clock", &Dx200State::clock)
      .def_readwrite("reserved1", &Dx200State::reserved1)
      .def_readwrite("robot1_pulses", &Dx200State::robot1_pulses)
      .def_readwrite("robot2_pulses", &Dx200State::robot2_pulses)
      .def_readwrite("station_pulses", &Dx200State::station_pulses)
      .def_readwrite("flags", &Dx200State::flags)
      .def_readwrite("reserved17", &Dx200State::reserved17)
      .def_readwrite("job_line", &Dx200State::job_line)
      .def_readwrite("job_step", &Dx200State::job_step)
      .def_readwrite("robot1_deg_e4", &Dx200State::robot1_deg_e4)
      .def_readwrite("robot2_deg_e4", &Dx200State::robot2_deg_e4)
      .def_readwrite("station_deg_e4", &Dx200State::station_deg_e4)
      .def_property_readonly("running", &Dx200State::running)
      .def_property_readonly("servo_on", &Dx200State::servo_on)
      .def("robot1_rad", &Dx200State::Robot1Rad, "MA2010 joints (rad) from the 0.0001 deg words.")
      .def("robot2_rad", &Dx200State::Robot2Rad, "MA1440 joints (rad) from the 0.0001 deg words.")
      .def("station_rad", &Dx200State::StationRad, "D500B joints (rad) from the 0.0001 deg words.");
  m.attr("DX200_STATE_BYTES") = static_cast<int>(arcloop::Dx200StateLayout::kBytes);
  m.def(
      "decode_dx200_state",
      [](py::bytes data) {
        const std::string s = data;
        Dx200State state;
        const auto status = arcloop::DecodeDx200State(reinterpret_cast<const std::uint8_t*>(s.data()), s.size(), &state);
        ARCLOOP_THROW_UNLESS(status == arcloop::Dx200DecodeStatus::kOk, "DX200 state packet must be ",
                             arcloop::Dx200StateLayout::kBytes, " bytes, got ", s.size());
        return state;
      },
      py::arg("data"), "Decodes one 136-byte state packet (ValueError on another size).");
  m.def(
      "encode_dx200_state",
      [](const Dx200State& state) {
        const auto bytes = arcloop::EncodeDx200State(state);
        return py::bytes(reinterpret_cast<const char*>(bytes.data()), bytes.size());
      },
      py::arg("state"), "Encodes a state into the 136-byte packet.");
}
