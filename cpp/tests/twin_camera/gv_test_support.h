#pragma once
// Test support for the twin's GigE Vision camera: a private network namespace (GigE Vision fixes the
// control port, 3956, so each test gets its own loopback), the camera program as a child process, a
// GigE Vision client built on Aravis's own ArvCamera (the independent reference), and frames with a
// pattern no other frame has. Not for production code.
#include <arpa/inet.h>
#include <fcntl.h>
#include <net/if.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <arv.h>
#include <gtest/gtest.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "arcloop/camera/frame_message.h"

namespace arcloop::testing {

/// Moves this process (and the children it starts from now on) into a network namespace of its own
/// with only a loopback interface, up: 127.0.0.1:3956 is then this test's alone and there is no other
/// interface any packet could leave by. Call before any thread starts. Without namespaces (no
/// privilege for CLONE_NEWNET, not even in a user namespace) it takes a machine-wide lock instead, so
/// tests that need 3956 run one after the other; returns false then.
inline bool EnterPrivateNetwork() {
  bool ok = ::unshare(CLONE_NEWNET) == 0;
  if (!ok) {
    const uid_t uid = ::getuid();
    const gid_t gid = ::getgid();
    if (::unshare(CLONE_NEWUSER | CLONE_NEWNET) == 0) {
      std::ofstream("/proc/self/setgroups") << "deny";
      std::ofstream("/proc/self/uid_map") << "0 " << uid << " 1";
      std::ofstream("/proc/self/gid_map") << "0 " << gid << " 1";
      ok = true;
    }
  }
  if (ok) {
    const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    ifreq ifr{};
    std::strncpy(ifr.ifr_name, "lo", IFNAMSIZ - 1);
    ok = fd >= 0 && ::ioctl(fd, SIOCGIFFLAGS, &ifr) == 0;
    ifr.ifr_flags = static_cast<short>(ifr.ifr_flags | IFF_UP);
    ok = ok && ::ioctl(fd, SIOCSIFFLAGS, &ifr) == 0;
    if (fd >= 0) ::close(fd);
  }
  if (!ok) {
    static int lock = ::open("/tmp/arcloop-gvcp-127.0.0.1.lock", O_CREAT | O_RDWR | O_CLOEXEC, 0666);
    if (lock >= 0) ::flock(lock, LOCK_EX);
  }
  return ok;
}

/// The camera program, its stdin, stdout and stderr on pipes; killed if still running when destroyed.
class GvCameraProcess {
 public:
  explicit GvCameraProcess(std::vector<std::string> args) {
    args.insert(args.begin(), ARCLOOP_GV_CAMERA_PATH);
    int in[2], out[2], err[2];
    if (::pipe2(in, O_CLOEXEC) != 0 || ::pipe2(out, O_CLOEXEC) != 0 || ::pipe2(err, O_CLOEXEC) != 0)
      throw std::runtime_error("pipe failed");
    pid_ = ::fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      ::dup2(in[0], 0);
      ::dup2(out[1], 1);
      ::dup2(err[1], 2);
      sigset_t none;
      sigemptyset(&none);
      ::sigprocmask(SIG_SETMASK, &none, nullptr);
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    ::close(in[0]);
    ::close(out[1]);
    ::close(err[1]);
    in_ = in[1];
    out_ = out[0];
    err_ = err[0];
    ::fcntl(err_, F_SETFL, O_NONBLOCK);
  }
  GvCameraProcess(const GvCameraProcess&) = delete;
  GvCameraProcess& operator=(const GvCameraProcess&) = delete;
  ~GvCameraProcess() {
    CloseInput();
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
    if (out_ >= 0) ::close(out_);
    if (err_ >= 0) ::close(err_);
  }

  /// The next JSON line on stdout within `timeout_s`; a null json on timeout or at the end.
  nlohmann::json ReadJson(double timeout_s) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    for (;;) {
      const std::size_t nl = buf_.find('\n');
      if (nl != std::string::npos) {
        const std::string line = buf_.substr(0, nl);
        buf_.erase(0, nl + 1);
        return nlohmann::json::parse(line);
      }
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()).count();
      if (left <= 0) return nullptr;
      pollfd p{out_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left)) <= 0) return nullptr;
      char chunk[4096];
      const ssize_t n = ::read(out_, chunk, sizeof chunk);
      if (n <= 0) return nullptr;
      buf_.append(chunk, static_cast<std::size_t>(n));
    }
  }
  /// The next line whose `key` is present (skipping others, e.g. "stats" events).
  nlohmann::json ReadUntil(const std::string& key, double timeout_s) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    for (;;) {
      const double left = std::chrono::duration<double>(deadline - std::chrono::steady_clock::now()).count();
      if (left <= 0) return nullptr;
      nlohmann::json j = ReadJson(left);
      if (j.is_null() || j.contains(key)) return j;
    }
  }
  /// Waits for {"event": "stream", "streaming": want}.
  bool WaitStreaming(bool want, double timeout_s) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    for (;;) {
      const double left = std::chrono::duration<double>(deadline - std::chrono::steady_clock::now()).count();
      if (left <= 0) return false;
      nlohmann::json j = ReadJson(left);
      if (j.is_null()) return false;
      if (j.value("event", "") == "stream" && j.value("streaming", !want) == want) return true;
    }
  }

  bool Write(const std::string& bytes) {
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::write(in_, bytes.data() + done, bytes.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) return false;
      done += static_cast<std::size_t>(n);
    }
    return true;
  }
  void CloseInput() {
    if (in_ >= 0) ::close(in_);
    in_ = -1;
  }
  /// Waits up to `timeout_s` for the exit; its status (128 + signal), or -1 if still running.
  int Wait(double timeout_s) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (!exited_ && std::chrono::steady_clock::now() < deadline) {
      int st = 0;
      if (::waitpid(pid_, &st, WNOHANG) == pid_) {
        exited_ = true;
        status_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      } else {
        ::usleep(5000);
      }
    }
    return exited_ ? status_ : -1;
  }
  std::string Stderr() {
    char chunk[4096];
    ssize_t n;
    while ((n = ::read(err_, chunk, sizeof chunk)) > 0) err_text_.append(chunk, static_cast<std::size_t>(n));
    return err_text_;
  }
  pid_t pid() const { return pid_; }

 private:
  pid_t pid_ = -1;
  int in_ = -1, out_ = -1, err_ = -1;
  bool exited_ = false;
  int status_ = 0;
  std::string buf_, err_text_;
};

/// Frame `k`'s pixels: a pattern of its own (every pixel depends on k, row and column).
inline cv::Mat PatternFrame(std::uint64_t k, int width = 320, int height = 240) {
  cv::Mat m(height, width, CV_16UC1);
  for (int r = 0; r < height; ++r) {
    auto* row = m.ptr<std::uint16_t>(r);
    for (int c = 0; c < width; ++c)
      row[c] = static_cast<std::uint16_t>((k * 40503u + static_cast<std::uint64_t>(r) * 331u + c * 7u) & 0xffff);
  }
  return m;
}

inline std::string FrameMessage(std::uint64_t index, std::int64_t t_ns, const cv::Mat& pixels) {
  FrameHeader h;
  h.frame_index = index;
  h.timestamp_ns = t_ns;
  return EncodeFrameMessage(h, pixels);
}

/// A GigE Vision client: Aravis's ArvCamera on a device opened by address (arv_gv_device_new: GVCP
/// unicast to 127.0.0.1 only, no discovery broadcast), a stream with `n_buffers` buffers.
class GvClient {
 public:
  struct Options {
    const char* pixel_format = "Mono16";
    int x = 0, y = 0, width = 320, height = 240;
    int packet_size = 0;       // 0: the camera's
    double frame_rate = 30.0;  // what a client asks (AcquisitionFrameRate); the twin sends when it renders
    int n_buffers = 256;
    bool packet_socket = true;  // false: a plain UDP socket (what a client without CAP_NET_RAW gets)
    int socket_buffer_bytes = 0;  // plain socket: SO_RCVBUF (0: Aravis's default, the payload size)
  };
  explicit GvClient(const Options& o) {
    GError* e = nullptr;
    GInetAddress* lo = g_inet_address_new_from_string("127.0.0.1");
    ArvDevice* device = arv_gv_device_new(lo, lo, &e);
    g_object_unref(lo);
    Check(e, "arv_gv_device_new");
    camera_ = arv_camera_new_with_device(device, &e);
    g_object_unref(device);
    Check(e, "arv_camera_new_with_device");
    if (!o.packet_socket)
      arv_camera_gv_set_stream_options(camera_, ARV_GV_STREAM_OPTION_PACKET_SOCKET_DISABLED);
    arv_camera_set_pixel_format_from_string(camera_, o.pixel_format, &e);
    Check(e, "PixelFormat");
    arv_camera_set_region(camera_, o.x, o.y, o.width, o.height, &e);
    Check(e, "region");
    arv_camera_set_frame_rate(camera_, o.frame_rate, &e);
    Check(e, "AcquisitionFrameRate");
    if (o.packet_size > 0) {
      arv_camera_gv_set_packet_size(camera_, o.packet_size, &e);
      Check(e, "GevSCPSPacketSize");
    }
    stream_ = arv_camera_create_stream(camera_, nullptr, nullptr, &e);
    Check(e, "create_stream");
    if (o.socket_buffer_bytes > 0)
      g_object_set(stream_, "socket-buffer", ARV_GV_STREAM_SOCKET_BUFFER_FIXED, "socket-buffer-size",
                   o.socket_buffer_bytes, nullptr);
    payload_ = arv_camera_get_payload(camera_, &e);
    Check(e, "PayloadSize");
    for (int i = 0; i < o.n_buffers; ++i) arv_stream_push_buffer(stream_, arv_buffer_new_allocate(payload_));
    arv_camera_start_acquisition(camera_, &e);
    Check(e, "AcquisitionStart");
  }
  GvClient(const GvClient&) = delete;
  GvClient& operator=(const GvClient&) = delete;
  ~GvClient() {
    if (camera_ != nullptr) arv_camera_stop_acquisition(camera_, nullptr);
    if (stream_ != nullptr) g_object_unref(stream_);
    if (camera_ != nullptr) g_object_unref(camera_);
  }
  /// The next buffer within `timeout_s` (give it back with Recycle), or nullptr.
  ArvBuffer* Pop(double timeout_s) {
    return arv_stream_timeout_pop_buffer(stream_, static_cast<guint64>(timeout_s * 1e6));
  }
  void Recycle(ArvBuffer* b) { arv_stream_push_buffer(stream_, b); }
  std::size_t payload() const { return payload_; }
  ArvCamera* camera() { return camera_; }
  /// (completed, failures, underruns) of the stream.
  std::array<guint64, 3> Statistics() {
    std::array<guint64, 3> s{};
    arv_stream_get_statistics(stream_, &s[0], &s[1], &s[2]);
    return s;
  }

 private:
  static void Check(GError* e, const char* what) {
    if (e != nullptr) {
      const std::string msg = std::string(what) + ": " + e->message;
      g_error_free(e);
      throw std::runtime_error(msg);
    }
  }
  ArvCamera* camera_ = nullptr;
  ArvStream* stream_ = nullptr;
  std::size_t payload_ = 0;
};

}  // namespace arcloop::testing
