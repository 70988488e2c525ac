#pragma once
// The DX200 state stream receiver: a UDP socket and a thread that decodes every datagram
// (arcloop/dx200_state.h) and hands it to a real-time sink. The thread never allocates,
// logs or blocks on a lock; bad datagrams are counted, not thrown.
#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <thread>

#include "arcloop/dx200/dx200_state.h"
#include "arcloop/daemon/steady_clock.h"

namespace arcloop::daemon {

class StateReceiver {
 public:
  /// Called on the receive thread for every decoded packet with its host receive time (s,
  /// steady clock). Must be real-time safe.
  using Sink = std::function<void(double t_host_s, const Dx200State& state)>;

  StateReceiver(const StateReceiver&) = delete;
  StateReceiver& operator=(const StateReceiver&) = delete;
  /// Binds host:port (port 0: a free one; see port()). `source` (an IPv4 address or a host name,
  /// resolved once here; empty: any) is the controller's address: a datagram from any other address
  /// is counted in foreign_packets() and dropped, never decoded. Throws std::runtime_error naming the
  /// address when it cannot bind or `source` does not resolve.
  StateReceiver(const std::string& host, int port, Sink sink, const std::string& source = "");
  ~StateReceiver();

  int port() const { return port_; }
  long packets() const { return packets_.load(); }
  long bad_packets() const { return bad_packets_.load(); }
  long foreign_packets() const { return foreign_packets_.load(); }  ///< from another address than `source`
  void Stop();

 private:
  void Run();
  int fd_{-1};
  int port_{0};
  Sink sink_;
  std::atomic<bool> stop_{false};
  std::atomic<long> packets_{0};
  std::atomic<long> bad_packets_{0};
  std::atomic<long> foreign_packets_{0};
  bool check_source_{false};
  std::uint32_t source_addr_{0};  ///< network byte order
  std::thread thread_;
};

}  // namespace arcloop::daemon
