#pragma once
// The DX200 state read over HSES (arcloop/dx200/hses_packet.h): a UDP socket and a thread that polls,
// at a fixed rate, the pulse positions of RB1 (MA2010), RB2 (MA1440) and ST1 (D500B), the status and the
// executing job's line, and hands each complete set to the same real-time sink the MotoPlus stream's
// StateReceiver feeds (state_receiver.h), stamped with the host steady clock.
//
// One poll sends every request at once (one request id each; or one after the other, `pipelined`
// false) and collects the answers by request id until all are in or the answer timeout has passed. A set is stamped with the midpoint between the
// send of the first request and the arrival of the last position answer (s, SteadySeconds()); the
// controller samples somewhere in that round trip. A poll with a missing answer (a stall, a lost
// datagram) is a counted timeout, one with a refused or malformed answer a counted bad answer: neither
// reaches the sink, so the joint-state buffer sees a gap, never a made-up state. Late answers to an
// earlier poll are counted (stale) and dropped.
//
// The Dx200State it builds: pulses as read; the 0.0001 deg words from the pulses and the cell's pulses
// per degree (CellModel::pulses_per_degree, the same table the controller side uses); flags from the
// status words (HsesStatusToDx200Flags); job line and step from 0x73 (0 when read_job is off);
// clock = host time in ms (HSES carries no controller clock; the daemon fuses by host time).
//
// Real-time: the poll thread allocates nothing, takes no lock, logs nothing (errors are kept in
// atomics; LastError() formats them off the thread).
#include <array>
#include <atomic>
#include <cstdint>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "arcloop/daemon/state_receiver.h"
#include "arcloop/dx200/dx200_state.h"
#include "arcloop/dx200/hses_packet.h"

namespace arcloop::daemon {

struct HsesPollerOptions {
  std::string host{"127.0.0.1"};  ///< controller address (controller.host), IPv4
  int port{HsesLayout::kRobotControlPort};  ///< robot control port (controller.hses_port)
  double rate_hz{200.0};          ///< polls per second (controller.state_poll_hz)
  /// Wait for a poll's answers (s); 0: max(10 ms, 4 poll periods).
  double answer_timeout_s{0.0};
  bool read_job{true};            ///< also read the executing job's line and step (0x73)
  /// true: a poll sends every request at once and matches the answers by request id (one round
  /// trip per poll); false: one request at a time (for a controller that refuses overlapping ones).
  bool pipelined{true};
  /// Pulses per degree of RB1 (MA2010), RB2 (MA1440) and ST1 (D500B); defaults: DefaultPulsesPerDegree.
  std::array<double, 6> robot1_pulses_per_degree{};
  std::array<double, 6> robot2_pulses_per_degree{};
  std::array<double, 2> station_pulses_per_degree{};
};

/// The options with the default pulses-per-degree table (kinematics.h) filled in.
HsesPollerOptions DefaultHsesPollerOptions();

class HsesStatePoller {
 public:
  using Sink = StateReceiver::Sink;

  /// What one poll asks for, in send order.
  enum Slot : int { kRobot1 = 0, kRobot2 = 1, kStation = 2, kStatus = 3, kJob = 4, kSlots = 5 };
  /// "RB1 position", "RB2 position", "ST1 position", "status", "job".
  static const char* SlotName(int slot);
  /// The request of a slot (request id 0).
  static HsesRequest SlotRequest(int slot);

  HsesStatePoller(const HsesStatePoller&) = delete;
  HsesStatePoller& operator=(const HsesStatePoller&) = delete;
  /// Opens the socket and starts polling. Throws std::runtime_error naming the address and key when
  /// the host is not an IPv4 address, the port or rate is out of range, or a pulses-per-degree value
  /// is not positive.
  HsesStatePoller(HsesPollerOptions options, Sink sink);
  ~HsesStatePoller();
  /// Stops the thread and closes the socket. Idempotent.
  void Stop();

  const HsesPollerOptions& options() const { return options_; }
  long polls() const { return polls_.load(); }          ///< polls sent
  long answers() const { return sets_.load(); }         ///< complete sets handed to the sink
  long timeouts() const { return timeouts_.load(); }    ///< polls that missed an answer
  long bad() const { return bad_.load(); }              ///< answers refused or malformed
  long stale() const { return stale_.load(); }          ///< late answers to an earlier poll, dropped
  double rate_hz() const { return rate_hz_.load(); }    ///< complete sets per second, last second
  /// Round trip of the last complete set, first request sent -> last answer (s); 0 before the first.
  double last_round_trip_s() const { return last_rtt_s_.load(); }
  double mean_round_trip_s() const;
  double max_round_trip_s() const { return max_rtt_s_.load(); }
  /// Host time (SteadySeconds) of the last complete set; 0 before the first.
  double last_answer_t() const { return last_set_t_.load(); }
  /// The last timeout or bad answer, naming the controller, the request and the code; "" if none.
  std::string LastError() const;
  /// {"host", "port", "poll_hz", "polls", "answers", "timeouts", "bad", "stale", "rate_hz",
  ///  "round_trip_ms": {"last", "mean", "max"}, "last_answer_age_s", "last_error"}.
  nlohmann::json StatusJson() const;

 private:
  void Run();
  // One poll; true when a complete set went to the sink.
  bool PollOnce();
  // Waits until `deadline_s` (SteadySeconds) or Stop(), dropping whatever arrives; false on Stop().
  bool SleepUntil(double deadline_s);
  void RecordError(int kind, int slot, HsesDecodeStatus status, const HsesAnswer* answer);

  HsesPollerOptions options_;
  Sink sink_;
  int fd_{-1};
  int wake_fd_{-1};
  int n_slots_{kSlots};
  double period_s_{0.005};
  double timeout_s_{0.02};
  std::uint8_t next_request_id_{1};
  std::array<HsesRequest, kSlots> requests_{};

  std::atomic<bool> stop_{false};
  std::atomic<long> polls_{0};
  std::atomic<long> sets_{0};
  std::atomic<long> timeouts_{0};
  std::atomic<long> bad_{0};
  std::atomic<long> stale_{0};
  std::atomic<double> rate_hz_{0.0};
  std::atomic<double> last_rtt_s_{0.0};
  std::atomic<double> sum_rtt_s_{0.0};
  std::atomic<double> max_rtt_s_{0.0};
  std::atomic<double> last_set_t_{0.0};
  // The last error: kind (0 none, 1 timeout, 2 bad answer), slot, decode status, answer status and
  // added status, and its host time.
  std::atomic<int> err_kind_{0};
  std::atomic<int> err_slot_{0};
  std::atomic<int> err_decode_{0};
  std::atomic<int> err_status_{0};
  std::atomic<int> err_added_{0};
  std::atomic<double> err_t_{0.0};
  std::thread thread_;
};

}  // namespace arcloop::daemon
