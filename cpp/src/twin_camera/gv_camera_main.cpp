// arcloop-gv-camera: the twin's GigE Vision camera (arcloop/twin_camera/gv_twin_camera.h).
//
//   arcloop-gv-camera [--address 127.0.0.1] [--serial TWIN01] [--width 320] [--height 240] [--fps 30]
//                     [--packet-size 1400] [--link-mbps 1000] [--log-level info]
//
// Input (stdin, a pipe): camera-frame messages (arcloop/camera/frame_message.h, the layout of the
// Zenoh frames), back to back; each is streamed once as a GigE Vision frame with its own timestamp.
// Output (stdout): one JSON object per line:
//   {"ready": true, "address", "gvcp_port", "device_id", "serial", "width", "height", "stream_source_port",
//    "replaced_sockets", "aravis", "pid"}                       once the camera answers on address:3956;
//   {"event": "stream", "streaming", "destination", "packet_size", "pixel_format", "region"}  when a
//    client starts or stops streaming (or changes what it streams);
//   {"event": "stats", <counters>}                             at most once a second while frames flow;
//   {"stopped": true, "reason": "eof"|"signal"|"input", <counters>}  at the end.
// Stops at the end of the input (the twin closed the pipe or died), on SIGTERM/SIGINT, or when its
// parent dies. Exit status: 0 stopped, 2 bad arguments, 3 the camera did not start (e.g. the GigE Vision
// port 3956 taken on that address), 4 the input is out of step (not a frame message).
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "arcloop/camera/frame_message.h"
#include "arcloop/twin_camera/gv_twin_camera.h"
#include "arcloop/twin_camera/gvsp_packet.h"
#include "arcloop/util/log.h"
#include "arcloop/util/throw.h"

namespace {

using arcloop::LogLevel;
using arcloop::twin_camera::GvStreamState;
using arcloop::twin_camera::GvTwinCamera;
using arcloop::twin_camera::GvTwinCameraConfig;
using arcloop::twin_camera::GvTwinCameraStats;

volatile sig_atomic_t g_signal = 0;
void OnSignal(int sig) { g_signal = sig; }

void Emit(const nlohmann::json& j) {
  const std::string line = j.dump() + "\n";
  std::fwrite(line.data(), 1, line.size(), stdout);
  std::fflush(stdout);
}

std::string Ip(std::uint32_t host_order) {
  return std::to_string(host_order >> 24) + "." + std::to_string((host_order >> 16) & 0xff) + "." +
         std::to_string((host_order >> 8) & 0xff) + "." + std::to_string(host_order & 0xff);
}

const char* PixelFormatName(std::uint32_t pf) {
  if (pf == arcloop::twin_camera::kPixelFormatMono16) return "Mono16";
  if (pf == arcloop::twin_camera::kPixelFormatMono8) return "Mono8";
  return "other";
}

nlohmann::json Counters(const GvTwinCameraStats& s, std::uint64_t input_rejected) {
  return {{"frames_received", s.frames_received},
          {"frames_sent", s.frames_sent},
          {"frames_without_client", s.frames_without_client},
          {"frames_rejected", s.frames_rejected + input_rejected},
          {"frames_repeated", s.frames_repeated},
          {"twin_index_gaps", s.twin_index_gaps},
          {"not_loopback", s.not_loopback},
          {"send_errors", s.send_errors},
          {"packets_sent", s.packets_sent}};
}

nlohmann::json StreamEvent(const GvStreamState& s) {
  return {{"event", "stream"},
          {"streaming", s.streaming},
          {"destination", Ip(s.destination_ip) + ":" + std::to_string(s.destination_port)},
          {"packet_size", s.packet_size},
          {"pixel_format", PixelFormatName(s.pixel_format)},
          {"region", {s.offset_x, s.offset_y, s.width, s.height}}};
}

bool SameStream(const GvStreamState& a, const GvStreamState& b) {
  return a.streaming == b.streaming && a.destination_ip == b.destination_ip &&
         a.destination_port == b.destination_port &&
         a.packet_size == b.packet_size && a.pixel_format == b.pixel_format && a.width == b.width &&
         a.height == b.height && a.offset_x == b.offset_x && a.offset_y == b.offset_y;
}

enum class ReadStatus { kOk, kEof, kError };

/// Reads exactly n bytes (blocking); kEof at the end of the input before n bytes.
ReadStatus ReadFull(int fd, char* out, std::size_t n) {
  std::size_t done = 0;
  while (done < n) {
    const ssize_t r = ::read(fd, out + done, n - done);
    if (r > 0) {
      done += static_cast<std::size_t>(r);
    } else if (r == 0) {
      return ReadStatus::kEof;
    } else if (errno != EINTR) {
      return ReadStatus::kError;
    }
  }
  return ReadStatus::kOk;
}

std::uint16_t Le16(const char* p) {
  return static_cast<std::uint16_t>(static_cast<unsigned char>(p[0]) | (static_cast<unsigned char>(p[1]) << 8));
}

void Usage() {
  std::fprintf(stderr,
               "usage: arcloop-gv-camera [--address 127.0.0.1] [--serial TWIN01] [--width 320] [--height 240]\n"
               "                         [--fps 30] [--packet-size 1400] [--link-mbps 1000] [--log-level info]\n"
               "Streams the camera-frame messages read on stdin as an Aravis fake GigE Vision camera on\n"
               "ADDRESS:3956 (loopback only). See cpp/src/twin_camera/gv_camera_main.cpp.\n");
}

}  // namespace

int main(int argc, char** argv) {
  arcloop::SetLogName("arcloop-gv-camera");
  GvTwinCameraConfig cfg;
  try {
    for (int i = 1; i < argc; ++i) {
      std::string arg = argv[i];
      std::string value;
      const std::size_t eq = arg.find('=');
      if (arg == "-h" || arg == "--help") {
        Usage();
        return 0;
      }
      if (eq != std::string::npos) {
        value = arg.substr(eq + 1);
        arg = arg.substr(0, eq);
      } else if (i + 1 < argc) {
        value = argv[++i];
      } else {
        ARCLOOP_THROW_UNLESS(false, arg, ": missing value");
      }
      auto number = [&](double lo, double hi) {
        std::size_t used = 0;
        double v = 0.0;
        try {
          v = std::stod(value, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        ARCLOOP_THROW_UNLESS(used == value.size() && v >= lo && v <= hi, arg, ": expected a number in [", lo, ", ",
                             hi, "], got '", value, "'");
        return v;
      };
      if (arg == "--address") cfg.address = value;
      else if (arg == "--serial") cfg.serial = value;
      else if (arg == "--width") cfg.width = static_cast<std::uint32_t>(number(1, 65535));
      else if (arg == "--height") cfg.height = static_cast<std::uint32_t>(number(1, 65535));
      else if (arg == "--fps") cfg.fps = number(1e-3, 1000);
      else if (arg == "--packet-size") cfg.packet_size = static_cast<std::uint32_t>(number(576, 65500));
      else if (arg == "--link-mbps") cfg.link_mbps = number(0, 1e6);
      else if (arg == "--log-level") arcloop::SetLogLevel(arcloop::ParseLogLevel(value));
      else ARCLOOP_THROW_UNLESS(false, "unknown option ", arg);
    }
  } catch (const arcloop::InvalidArgument& e) {
    std::fprintf(stderr, "arcloop-gv-camera: error: %s\n", e.what());
    Usage();
    return 2;
  }

  // SIGTERM/SIGINT/SIGHUP are blocked in every thread (Aravis's included) and taken only inside ppoll.
  sigset_t stop_signals, wait_mask;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &stop_signals, &wait_mask);
  sigdelset(&wait_mask, SIGTERM);
  sigdelset(&wait_mask, SIGINT);
  sigdelset(&wait_mask, SIGHUP);
  struct sigaction sa{};
  sa.sa_handler = OnSignal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGHUP, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);
  const pid_t parent = getppid();
  prctl(PR_SET_PDEATHSIG, SIGTERM);
  if (getppid() != parent) return 0;  // the parent died before prctl
  // A deeper pipe: a few frames of slack for the twin (best effort; Linux's limit is pipe-max-size).
  fcntl(STDIN_FILENO, F_SETPIPE_SZ, 1 << 20);

  std::unique_ptr<GvTwinCamera> camera;
  try {
    camera = std::make_unique<GvTwinCamera>(cfg);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "arcloop-gv-camera: error: %s\n", e.what());
    return 3;
  }
  Emit({{"ready", true},
        {"address", cfg.address},
        {"gvcp_port", 3956},
        {"device_id", cfg.serial},
        {"serial", cfg.serial},
        {"width", cfg.width},
        {"height", cfg.height},
        {"link_mbps", cfg.link_mbps},
        {"stream_source_port", camera->stream_source_port()},
        {"replaced_sockets", camera->replaced_sockets()},
        {"aravis", arcloop::twin_camera::AravisVersion()},
        {"pid", static_cast<int>(getpid())}});
  arcloop::Log(LogLevel::kInfo, "twin GigE Vision camera ", cfg.serial, " on ", cfg.address, ":3956, ", cfg.width,
               "x", cfg.height, " (replaced ", camera->replaced_sockets(), " non-loopback socket(s))");

  // One message buffer: the largest header we accept plus a full-size Mono16 frame.
  constexpr std::size_t kMaxHeader = 256;
  std::vector<char> message(kMaxHeader + static_cast<std::size_t>(cfg.width) * cfg.height * 2);
  std::uint64_t input_rejected = 0;
  std::array<bool, 8> logged{};  // per GvSendResult: logged once
  GvStreamState last_state;
  auto last_stats = std::chrono::steady_clock::now();
  std::uint64_t stats_mark = ~0ull;
  std::string reason = "eof";
  int status = 0;
  pollfd pfd{STDIN_FILENO, POLLIN, 0};
  const timespec tick{0, 100 * 1000 * 1000};
  for (;;) {
    const int ready = ppoll(&pfd, 1, &tick, &wait_mask);
    if (g_signal != 0) {
      reason = "signal";
      break;
    }
    if (ready > 0) {
      char* p = message.data();
      ReadStatus r = ReadFull(STDIN_FILENO, p, arcloop::kFrameHeaderSize);
      if (r == ReadStatus::kEof) break;
      if (r != ReadStatus::kError && std::memcmp(p, arcloop::kFrameMagic, 4) != 0) r = ReadStatus::kError;
      const std::size_t header_size = Le16(p + 6);
      const std::size_t width = Le16(p + 8), height = Le16(p + 10);
      const std::size_t bpp = p[12] == arcloop::kFrameDtypeUint16 ? 2 : (p[12] == arcloop::kFrameDtypeUint8 ? 1 : 0);
      if (r == ReadStatus::kError || Le16(p + 4) != arcloop::kFrameVersion || header_size < arcloop::kFrameHeaderSize ||
          header_size > kMaxHeader || bpp == 0) {
        std::fprintf(stderr,
                     "arcloop-gv-camera: error: the frame input is not a sequence of camera-frame messages "
                     "(magic, version, header size or dtype wrong after %llu frames): stopping\n",
                     static_cast<unsigned long long>(camera->stats().frames_received + input_rejected));
        reason = "input";
        status = 4;
        break;
      }
      const std::size_t total = header_size + width * height * bpp;
      if (total > message.size()) {
        // A frame larger than the sensor: read it through and count it.
        std::size_t left = total - arcloop::kFrameHeaderSize;
        while (left > 0 && r == ReadStatus::kOk) {
          const std::size_t n = std::min(left, message.size());
          r = ReadFull(STDIN_FILENO, p, n);
          left -= n;
        }
        if (r != ReadStatus::kOk) break;
        if (input_rejected++ == 0)
          arcloop::Log(LogLevel::kWarning, "a ", width, "x", height, " frame on a ", cfg.width, "x", cfg.height,
                       " camera: not sent (counted in frames_rejected)");
        continue;
      }
      r = ReadFull(STDIN_FILENO, p + arcloop::kFrameHeaderSize, total - arcloop::kFrameHeaderSize);
      if (r != ReadStatus::kOk) break;  // the end of the input inside a frame: the twin stopped
      arcloop::FrameHeader header;
      cv::Mat pixels;
      const auto st = arcloop::DecodeFrameMessage(std::string_view(p, total), &header, &pixels);
      if (st != arcloop::FrameDecodeStatus::kOk) {
        if (input_rejected++ == 0)
          arcloop::Log(LogLevel::kWarning, "frame input: ", arcloop::ToString(st), " (counted in frames_rejected)");
        continue;
      }
      const auto result = camera->Send(header, pixels);
      const auto kind = static_cast<std::size_t>(result);
      if (result != arcloop::twin_camera::GvSendResult::kSent &&
          result != arcloop::twin_camera::GvSendResult::kNoClient && kind < logged.size() && !logged[kind]) {
        logged[kind] = true;
        arcloop::Log(LogLevel::kWarning, "frame ", header.frame_index, " not sent: ",
                     arcloop::twin_camera::ToString(result), " (counted; logged once)");
      }
    } else if (ready < 0 && errno != EINTR) {
      reason = "input";
      break;
    }
    const GvStreamState s = camera->stream_state();
    if (!SameStream(s, last_state)) {
      Emit(StreamEvent(s));
      last_state = s;
    }
    const auto now = std::chrono::steady_clock::now();
    const std::uint64_t mark = camera->stats().frames_received + input_rejected;
    if (mark != stats_mark && now - last_stats >= std::chrono::seconds(1)) {
      nlohmann::json j = Counters(camera->stats(), input_rejected);
      j["event"] = "stats";
      Emit(j);
      last_stats = now;
      stats_mark = mark;
    }
  }
  nlohmann::json end = Counters(camera->stats(), input_rejected);
  end["stopped"] = true;
  end["reason"] = reason;
  camera.reset();  // stops Aravis's thread and closes its sockets
  Emit(end);
  return status;
}
