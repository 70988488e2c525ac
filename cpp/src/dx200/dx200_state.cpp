#include "arcloop/dx200/dx200_state.h"

#include <cmath>
#include <cstring>
#include <limits>

namespace arcloop {

namespace {
constexpr double kDegE4ToRad = M_PI / 180.0 / 10000.0;

// Little-endian on every host (byte by byte, no aliasing).
std::int32_t ReadWord(const std::uint8_t* data, int word) {
  const std::uint8_t* p = data + 4 * word;
  const std::uint32_t u = static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
                          (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
  std::int32_t v;
  std::memcpy(&v, &u, sizeof v);
  return v;
}

void WriteWord(std::uint8_t* data, int word, std::int32_t v) {
  std::uint32_t u;
  std::memcpy(&u, &v, sizeof u);
  std::uint8_t* p = data + 4 * word;
  p[0] = static_cast<std::uint8_t>(u & 0xff);
  p[1] = static_cast<std::uint8_t>((u >> 8) & 0xff);
  p[2] = static_cast<std::uint8_t>((u >> 16) & 0xff);
  p[3] = static_cast<std::uint8_t>((u >> 24) & 0xff);
}

template <int N>
void ReadVector(const std::uint8_t* data, int first, Eigen::Matrix<std::int32_t, N, 1>* v) {
  for (int i = 0; i < N; ++i) (*v)(i) = ReadWord(data, first + i);
}

template <int N>
void WriteVector(std::uint8_t* data, int first, const Eigen::Matrix<std::int32_t, N, 1>& v) {
  for (int i = 0; i < N; ++i) WriteWord(data, first + i, v(i));
}

constexpr double kRadToDeg = 180.0 / M_PI;   // the constant of Python's math.degrees

std::int32_t SaturatedWord(double x) {
  const double r = std::nearbyint(x);
  if (!(r >= -2147483648.0)) return std::numeric_limits<std::int32_t>::min();   // NaN too
  if (r > 2147483647.0) return std::numeric_limits<std::int32_t>::max();
  return static_cast<std::int32_t>(r);
}

template <int N>
void FillJoints(const Eigen::Matrix<double, N, 1>& q_rad, const Dx200PulsesPerDegree& ppd, int first_ppd,
                Eigen::Matrix<std::int32_t, N, 1>* pulses, Eigen::Matrix<std::int32_t, N, 1>* deg_e4) {
  for (int i = 0; i < N; ++i) {
    const double deg = q_rad(i) * kRadToDeg;
    (*pulses)(i) = SaturatedWord(deg * ppd(first_ppd + i));
    (*deg_e4)(i) = SaturatedWord(deg * 1e4);
  }
}
}  // namespace

Dx200State Dx200StateFromRad(double time_s, const Vector6d& robot1_rad, const Vector6d& robot2_rad,
                             const Eigen::Vector2d& station_rad, std::uint32_t flags, std::int32_t job_line,
                             std::int32_t job_step, const Dx200PulsesPerDegree& pulses_per_degree) noexcept {
  Dx200State s;
  const double ms = std::nearbyint(time_s * 1000.0);
  // the low 31 bits of the ms count (the controller's word wraps); a time beyond int64 or NaN reads 0
  const std::int64_t ticks = (ms >= 0.0 && ms < 9.2e18) ? static_cast<std::int64_t>(ms) : 0;
  s.clock = static_cast<std::int32_t>(ticks & 0x7FFFFFFF);
  FillJoints<6>(robot1_rad, pulses_per_degree, 0, &s.robot1_pulses, &s.robot1_deg_e4);
  FillJoints<6>(robot2_rad, pulses_per_degree, 6, &s.robot2_pulses, &s.robot2_deg_e4);
  FillJoints<2>(station_rad, pulses_per_degree, 12, &s.station_pulses, &s.station_deg_e4);
  s.flags = flags;
  s.job_line = job_line;
  s.job_step = job_step;
  return s;
}

Vector6d Dx200State::Robot1Rad() const { return robot1_deg_e4.cast<double>() * kDegE4ToRad; }
Vector6d Dx200State::Robot2Rad() const { return robot2_deg_e4.cast<double>() * kDegE4ToRad; }
Eigen::Vector2d Dx200State::StationRad() const { return station_deg_e4.cast<double>() * kDegE4ToRad; }

Dx200DecodeStatus DecodeDx200State(const std::uint8_t* data, std::size_t size, Dx200State* state) noexcept {
  using L = Dx200StateLayout;
  if (data == nullptr || state == nullptr || size != L::kBytes) return Dx200DecodeStatus::kWrongSize;
  state->clock = ReadWord(data, L::kClock);
  state->reserved1 = ReadWord(data, L::kReserved1);
  ReadVector<6>(data, L::kRobot1Pulses, &state->robot1_pulses);
  ReadVector<6>(data, L::kRobot2Pulses, &state->robot2_pulses);
  ReadVector<2>(data, L::kStationPulses, &state->station_pulses);
  state->flags = static_cast<std::uint32_t>(ReadWord(data, L::kFlags));
  state->reserved17 = ReadWord(data, L::kReserved17);
  state->job_line = ReadWord(data, L::kJobLine);
  state->job_step = ReadWord(data, L::kJobStep);
  ReadVector<6>(data, L::kRobot1DegE4, &state->robot1_deg_e4);
  ReadVector<6>(data, L::kRobot2DegE4, &state->robot2_deg_e4);
  ReadVector<2>(data, L::kStationDegE4, &state->station_deg_e4);
  return Dx200DecodeStatus::kOk;
}

std::array<std::uint8_t, Dx200StateLayout::kBytes> EncodeDx200State(const Dx200State& s) noexcept {
  using L = Dx200StateLayout;
  std::array<std::uint8_t, L::kBytes> out{};
  WriteWord(out.data(), L::kClock, s.clock);
  WriteWord(out.data(), L::kReserved1, s.reserved1);
  WriteVector<6>(out.data(), L::kRobot1Pulses, s.robot1_pulses);
  WriteVector<6>(out.data(), L::kRobot2Pulses, s.robot2_pulses);
  WriteVector<2>(out.data(), L::kStationPulses, s.station_pulses);
  std::int32_t flags;
  std::memcpy(&flags, &s.flags, sizeof flags);
  WriteWord(out.data(), L::kFlags, flags);
  WriteWord(out.data(), L::kReserved17, s.reserved17);
  WriteWord(out.data(), L::kJobLine, s.job_line);
  WriteWord(out.data(), L::kJobStep, s.job_step);
  WriteVector<6>(out.data(), L::kRobot1DegE4, s.robot1_deg_e4);
  WriteVector<6>(out.data(), L::kRobot2DegE4, s.robot2_deg_e4);
  WriteVector<2>(out.data(), L::kStationDegE4, s.station_deg_e4);
  return out;
}

}  // namespace arcloop
