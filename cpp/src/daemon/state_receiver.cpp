#include "arcloop/daemon/state_receiver.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <stdexcept>

namespace arcloop::daemon {

StateReceiver::StateReceiver(const std::string& host, int port, Sink sink, const std::string& source)
    : sink_(std::move(sink)) {
  if (!source.empty()) {
    in_addr a{};
    if (::inet_pton(AF_INET, source.c_str(), &a) != 1) {
      addrinfo hints{};
      hints.ai_family = AF_INET;
      hints.ai_socktype = SOCK_DGRAM;
      addrinfo* res = nullptr;
      const int rc = ::getaddrinfo(source.c_str(), nullptr, &hints, &res);
      if (rc != 0 || res == nullptr)
        throw std::runtime_error("state stream: controller.host '" + source + "' does not resolve to an IPv4 address" +
                                 (rc != 0 ? std::string(": ") + ::gai_strerror(rc) : std::string()));
      a = reinterpret_cast<sockaddr_in*>(res->ai_addr)->sin_addr;
      ::freeaddrinfo(res);
    }
    check_source_ = true;
    source_addr_ = a.s_addr;
  }
  fd_ = ::socket(AF_INET, SOCK_DGRAM, 0);
  if (fd_ < 0) throw std::runtime_error(std::string("state stream: socket: ") + std::strerror(errno));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (::inet_pton(AF_INET, host.c_str(), &addr.sin_addr) != 1) {
    ::close(fd_);
    throw std::runtime_error("state stream: controller.state_host '" + host + "' is not an IPv4 address");
  }
  if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    const std::string err = std::strerror(errno);
    ::close(fd_);
    throw std::runtime_error("state stream: cannot bind udp " + host + ":" + std::to_string(port) + ": " + err);
  }
  socklen_t len = sizeof addr;
  ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  thread_ = std::thread([this] { Run(); });
}

StateReceiver::~StateReceiver() { Stop(); }

void StateReceiver::Stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (fd_ >= 0) {
    ::close(fd_);
    fd_ = -1;
  }
}

void StateReceiver::Run() {
  std::uint8_t buf[512];
  Dx200State state;
  while (!stop_.load(std::memory_order_relaxed)) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, 50) <= 0) continue;  // wake up to see stop_
    sockaddr_in from{};
    socklen_t from_len = sizeof from;
    const ssize_t n = ::recvfrom(fd_, buf, sizeof buf, 0, reinterpret_cast<sockaddr*>(&from), &from_len);
    if (n <= 0) continue;
    if (check_source_ && from.sin_addr.s_addr != source_addr_) {  // not the controller: never decoded
      foreign_packets_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    const double t = SteadySeconds();
    if (DecodeDx200State(buf, static_cast<std::size_t>(n), &state) != Dx200DecodeStatus::kOk) {
      bad_packets_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    packets_.fetch_add(1, std::memory_order_relaxed);
    sink_(t, state);
  }
}

}  // namespace arcloop::daemon
