// arcloop.core.Dx200State, decode_dx200_state(bytes), encode_dx200_state(state), DX200_FLAGS: the
// state packet codec, the one owner of its layout; Python uses it through arcloop.dx200.state.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <utility>
#include <vector>

#include "arcloop/dx200/dx200_state.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

namespace {
// The flag bits of word 16 by the names Python uses (arcloop.dx200.state.FLAGS), in bit order.
constexpr std::pair<const char*, arcloop::Dx200Flag> kFlagNames[] = {
    {"STEP", arcloop::kDx200Step},       {"1_CYCLE", arcloop::kDx200OneCycle},
    {"AUTO", arcloop::kDx200Auto},       {"RUNNING", arcloop::kDx200Running},
    {"HOLD", arcloop::kDx200Hold},       {"SAFETY_SPEED", arcloop::kDx200SafetySpeed},
    {"TEACH", arcloop::kDx200Teach},     {"PLAY", arcloop::kDx200Play},
    {"COMMAND_REMOTE", arcloop::kDx200CommandRemote}, {"ALARM", arcloop::kDx200Alarm},
    {"ERROR", arcloop::kDx200Error},     {"SERVO_ON", arcloop::kDx200ServoOn},
};
}  // namespace

ARCLOOP_PYBIND(dx200_state) {
  using arcloop::Dx200State;
  py::class_<Dx200State>(m, "Dx200State",
                         "One DX200 state packet (34 LE int32). Joints in pulses and 0.0001 deg; clock in "
                         "controller ticks; job_line with NOP = 0.")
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
      .def(py::init([](std::int32_t clock, std::int32_t reserved1, const arcloop::Vector6i& robot1_pulses,
                       const arcloop::Vector6i& robot2_pulses, const arcloop::Vector2i& station_pulses,
                       std::uint32_t flags, std::int32_t reserved17, std::int32_t job_line, std::int32_t job_step,
                       const arcloop::Vector6i& robot1_deg_e4, const arcloop::Vector6i& robot2_deg_e4,
                       const arcloop::Vector2i& station_deg_e4) {
             return Dx200State{clock,      reserved1, robot1_pulses, robot2_pulses, station_pulses, flags,
                               reserved17, job_line,  job_step,      robot1_deg_e4, robot2_deg_e4,  station_deg_e4};
           }),
           py::kw_only(), py::arg("clock") = 0, py::arg("reserved1") = 0,
           py::arg("robot1_pulses") = arcloop::Vector6i::Zero().eval(),
           py::arg("robot2_pulses") = arcloop::Vector6i::Zero().eval(),
           py::arg("station_pulses") = arcloop::Vector2i::Zero().eval(), py::arg("flags") = 0u,
           py::arg("reserved17") = 0, py::arg("job_line") = 0, py::arg("job_step") = 0,
           py::arg("robot1_deg_e4") = arcloop::Vector6i::Zero().eval(),
           py::arg("robot2_deg_e4") = arcloop::Vector6i::Zero().eval(),
           py::arg("station_deg_e4") = arcloop::Vector2i::Zero().eval(),
           "A state from keyword fields (the rest zero), as the emulator builds it.")
      .def("has", [](const Dx200State& s, std::uint32_t flag) { return (s.flags & flag) != 0; }, py::arg("flag"),
           "Whether any bit of `flag` (DX200_FLAGS values) is set.")
      .def(
          "flag_names",
          [](const Dx200State& s) {
            std::vector<std::string> names;
            for (const auto& [name, bit] : kFlagNames)
              if (s.flags & bit) names.emplace_back(name);
            return names;
          },
          "Names of the set flags, in bit order.")
      .def_property_readonly("running", &Dx200State::running)
      .def_property_readonly("servo_on", &Dx200State::servo_on)
      .def("robot1_rad", &Dx200State::Robot1Rad, "MA2010 joints (rad) from the 0.0001 deg words.")
      .def("robot2_rad", &Dx200State::Robot2Rad, "MA1440 joints (rad) from the 0.0001 deg words.")
      .def("station_rad", &Dx200State::StationRad, "D500B joints (rad) from the 0.0001 deg words.");
  m.attr("DX200_STATE_BYTES") = static_cast<int>(arcloop::Dx200StateLayout::kBytes);
  py::dict flags;
  for (const auto& [name, bit] : kFlagNames) flags[name] = static_cast<std::uint32_t>(bit);
  m.attr("DX200_FLAGS") = flags;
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
  struct StateEncoder {
    arcloop::Dx200PulsesPerDegree ppd;
  };
  py::class_<StateEncoder>(m, "Dx200StateEncoder",
                           "The emulator's state packets from joint angles (rad): Dx200StateFromRad, then encoded.")
      .def(py::init([](const Eigen::Matrix<double, 6, 1>& robot1, const Eigen::Matrix<double, 6, 1>& robot2,
                       const Eigen::Vector2d& station) {
             StateEncoder e;
             e.ppd << robot1, robot2, station;
             ARCLOOP_THROW_UNLESS(e.ppd.allFinite() && (e.ppd.array() > 0.0).all(),
                                  "pulses per degree must be finite and > 0");
             return e;
           }),
           py::arg("robot1_pulses_per_degree"), py::arg("robot2_pulses_per_degree"),
           py::arg("station_pulses_per_degree"))
      .def(
          "encode",
          [](const StateEncoder& e, double time_s, const arcloop::Vector6d& robot1_rad,
             const arcloop::Vector6d& robot2_rad, const Eigen::Vector2d& station_rad, std::uint32_t flags,
             std::int32_t job_line, std::int32_t job_step) {
            const auto bytes = arcloop::EncodeDx200State(arcloop::Dx200StateFromRad(
                time_s, robot1_rad, robot2_rad, station_rad, flags, job_line, job_step, e.ppd));
            return py::bytes(reinterpret_cast<const char*>(bytes.data()), bytes.size());
          },
          py::arg("time_s"), py::arg("robot1_rad"), py::arg("robot2_rad"), py::arg("station_rad"), py::arg("flags"),
          py::arg("job_line"), py::arg("job_step"),
          "The 136-byte packet at controller time time_s (s) of the joints (rad): MA2010, MA1440, D500B.");
  m.def(
      "encode_dx200_state",
      [](const Dx200State& state) {
        const auto bytes = arcloop::EncodeDx200State(state);
        return py::bytes(reinterpret_cast<const char*>(bytes.data()), bytes.size());
      },
      py::arg("state"), "Encodes a state into the 136-byte packet.");
}
