#pragma once
// The DX200 state stream packet (MotoPlus app, UDP port 11000): the one definition of its layout.
// 34 little-endian int32 words = 136 bytes (docs/dx200.md). The Python side (arcloop.dx200.state)
// is tested byte for byte against this code through arcloop.core.decode_dx200_state.
//
// Units: joints in controller pulses (pulses per degree: DefaultPulsesPerDegree, kinematics.h) and in
// 0.0001 deg; clock in controller ticks (ms in the emulator); job line as the controller counts it
// (NOP = line 0).
#include <Eigen/Core>

#include <array>
#include <cstddef>
#include <cstdint>

namespace arcloop {

/// Word offsets of each field in the packet.
struct Dx200StateLayout {
  static constexpr int kWords = 34;
  static constexpr std::size_t kBytes = 4 * kWords;  // 136
  static constexpr int kClock = 0;
  static constexpr int kReserved1 = 1;
  static constexpr int kRobot1Pulses = 2;    // [2, 8)
  static constexpr int kRobot2Pulses = 8;    // [8, 14)
  static constexpr int kStationPulses = 14;  // [14, 16)
  static constexpr int kFlags = 16;
  static constexpr int kReserved17 = 17;
  static constexpr int kJobLine = 18;
  static constexpr int kJobStep = 19;
  static constexpr int kRobot1DegE4 = 20;    // [20, 26), 0.0001 deg
  static constexpr int kRobot2DegE4 = 26;    // [26, 32)
  static constexpr int kStationDegE4 = 32;   // [32, 34)
};

/// Status flags of word 16.
enum Dx200Flag : std::uint32_t {
  kDx200Step = 0x01,
  kDx200OneCycle = 0x02,
  kDx200Auto = 0x04,
  kDx200Running = 0x08,
  kDx200Hold = 0x10,
  kDx200SafetySpeed = 0x20,
  kDx200Teach = 0x40,
  kDx200Play = 0x80,
  kDx200CommandRemote = 0x100,
  kDx200Alarm = 0x200,
  kDx200Error = 0x400,
  kDx200ServoOn = 0x800,
};

using Vector6i = Eigen::Matrix<std::int32_t, 6, 1>;
using Vector2i = Eigen::Matrix<std::int32_t, 2, 1>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

/// One decoded packet. Plain value type (copyable, no allocation).
struct Dx200State {
  std::int32_t clock = 0;              ///< controller clock (ticks; ms in the emulator)
  std::int32_t reserved1 = 0;          ///< word 1, unused by arcloop (kept for exact re-encoding)
  Vector6i robot1_pulses = Vector6i::Zero();   ///< MA2010 joints (pulses)
  Vector6i robot2_pulses = Vector6i::Zero();   ///< MA1440 joints (pulses)
  Vector2i station_pulses = Vector2i::Zero();  ///< D500B joints (pulses)
  std::uint32_t flags = 0;             ///< Dx200Flag bits
  std::int32_t reserved17 = 0;         ///< word 17, unused by arcloop
  std::int32_t job_line = 0;           ///< line of the running job (NOP = 0)
  std::int32_t job_step = 0;           ///< step (motion) number of the running job
  Vector6i robot1_deg_e4 = Vector6i::Zero();   ///< MA2010 joints (0.0001 deg)
  Vector6i robot2_deg_e4 = Vector6i::Zero();   ///< MA1440 joints (0.0001 deg)
  Vector2i station_deg_e4 = Vector2i::Zero();  ///< D500B joints (0.0001 deg)

  bool Has(Dx200Flag f) const { return (flags & f) != 0; }
  bool running() const { return Has(kDx200Running); }
  bool servo_on() const { return Has(kDx200ServoOn); }
  /// MA2010 joints (rad) from the 0.0001 deg words.
  Vector6d Robot1Rad() const;
  /// MA1440 joints (rad) from the 0.0001 deg words.
  Vector6d Robot2Rad() const;
  /// D500B joints (rad) from the 0.0001 deg words.
  Eigen::Vector2d StationRad() const;
};

enum class Dx200DecodeStatus { kOk, kWrongSize };

/// Decodes one datagram. Real-time safe: no allocation, no throw; a datagram of the wrong size
/// leaves `state` untouched and returns kWrongSize.
Dx200DecodeStatus DecodeDx200State(const std::uint8_t* data, std::size_t size, Dx200State* state) noexcept;

/// Pulses per degree of the packet's 14 joints: MA2010 (6), MA1440 (6), D500B (2).
using Dx200PulsesPerDegree = Eigen::Matrix<double, 14, 1>;

/// The state of joint angles (rad) at controller time `time_s` (s), as the emulator fills its packets:
/// pulses = rint(deg x pulses per degree), 0.0001 deg = rint(deg x 1e4), clock = rint(ms) & 0x7FFFFFFF
/// (rint: to nearest, ties to even, as NumPy's rint and Python's round); a joint word outside int32
/// saturates. Real-time safe: no allocation, no throw.
Dx200State Dx200StateFromRad(double time_s, const Vector6d& robot1_rad, const Vector6d& robot2_rad,
                             const Eigen::Vector2d& station_rad, std::uint32_t flags, std::int32_t job_line,
                             std::int32_t job_step, const Dx200PulsesPerDegree& pulses_per_degree) noexcept;

/// Encodes a state into the 136-byte packet (the emulator's and the tests' direction).
std::array<std::uint8_t, Dx200StateLayout::kBytes> EncodeDx200State(const Dx200State& state) noexcept;

}  // namespace arcloop
