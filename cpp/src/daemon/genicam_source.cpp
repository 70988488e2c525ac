#include "arcloop/daemon/genicam_source.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <arv.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "arcloop/daemon/steady_clock.h"
#include "arcloop/util/log.h"
#include "arcloop/util/throw.h"

namespace arcloop::daemon {
namespace {

constexpr std::uint16_t kGvcpPort = 3956;
// A clock sample this far above the estimate (s) means the camera clock went backwards.
constexpr double kClockJumpS = 1.0;
// Longest single wait for a buffer (s): the thread checks stop and the gap timer this often.
constexpr double kPopSliceS = 0.05;
// A failing re-open is logged on its first failure and then at most this often (s).
constexpr double kReopenLogPeriodS = 10.0;

std::string TakeMessage(GError*& error) {
  std::string msg = error != nullptr && error->message != nullptr ? error->message : "unknown error";
  g_clear_error(&error);
  return msg;
}

bool ParseIpv4(const std::string& text, in_addr* out) { return inet_pton(AF_INET, text.c_str(), out) == 1; }

std::string Ipv4String(const in_addr& a) {
  char buf[INET_ADDRSTRLEN] = {0};
  inet_ntop(AF_INET, &a, buf, sizeof buf);
  return buf;
}

// The host address the kernel would send to `device` from: connect() on a UDP socket picks the
// route and the source address without sending anything.
bool InterfaceAddressFor(const in_addr& device, in_addr* out, std::string* error) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    *error = std::string("socket: ") + std::strerror(errno);
    return false;
  }
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(kGvcpPort);
  to.sin_addr = device;
  bool ok = ::connect(fd, reinterpret_cast<const sockaddr*>(&to), sizeof to) == 0;
  if (!ok) *error = std::string("no route to the camera: ") + std::strerror(errno);
  sockaddr_in local{};
  socklen_t len = sizeof local;
  if (ok && ::getsockname(fd, reinterpret_cast<sockaddr*>(&local), &len) != 0) {
    *error = std::string("getsockname: ") + std::strerror(errno);
    ok = false;
  }
  ::close(fd);
  if (ok) *out = local.sin_addr;
  return ok;
}

const char* StatusName(ArvBufferStatus s) {
  switch (s) {
    case ARV_BUFFER_STATUS_SUCCESS: return "success";
    case ARV_BUFFER_STATUS_CLEARED: return "cleared";
    case ARV_BUFFER_STATUS_TIMEOUT: return "timeout";
    case ARV_BUFFER_STATUS_MISSING_PACKETS: return "missing packets";
    case ARV_BUFFER_STATUS_WRONG_PACKET_ID: return "wrong packet id";
    case ARV_BUFFER_STATUS_SIZE_MISMATCH: return "size mismatch";
    case ARV_BUFFER_STATUS_FILLING: return "filling";
    case ARV_BUFFER_STATUS_ABORTED: return "aborted";
    default: return "unknown";
  }
}

// Frames the camera's frame counter skipped between two consecutive frames. GigE Vision 1.x
// block ids are 16-bit and cycle 1..65535 (0 is never used); extended ids are 64-bit.
long FrameIdGap(std::uint64_t previous, std::uint64_t id) {
  if (id > previous) return static_cast<long>(std::min<std::uint64_t>(id - previous - 1, 1u << 30));
  if (previous <= 0xFFFF && id < previous && previous - id > 0x8000)  // 16-bit wrap
    return static_cast<long>(id + 0xFFFF - previous - 1);
  return 0;  // repeated or restarted counter: nothing to count
}

}  // namespace

// ---- options -----------------------------------------------------------------------

GenicamSourceOptions GenicamSourceOptions::FromConfig(const nlohmann::json& source) {
  GenicamSourceOptions o;
  auto get = [&](const char* key, auto fallback) {
    using T = decltype(fallback);
    if (!source.contains(key)) return fallback;
    try {
      return source.at(key).get<T>();
    } catch (const nlohmann::json::exception& e) {
      throw InvalidArgument(std::string("camera.source.") + key + ": " + e.what());
    }
  };
  o.uri = get("uri", std::string());
  o.pixel_format = get("pixel_format", o.pixel_format);
  o.fps = get("fps", o.fps);
  o.roi = get("roi", std::vector<int>());
  o.packet_size = get("packet_size", o.packet_size);
  o.timeout_s = get("timeout_s", o.timeout_s);
  o.open_timeout_s = get("open_timeout_s", o.open_timeout_s);
  o.packet_socket = get("packet_socket", o.packet_socket);
  o.n_buffers = get("n_buffers", o.n_buffers);
  o.stream_nice = get("stream_nice", o.stream_nice);
  o.Validate();
  return o;
}

void GenicamSourceOptions::Validate() const {
  ARCLOOP_THROW_UNLESS(!uri.empty(), "camera.source.uri: a genicam source needs the camera's device id or IP address");
  ARCLOOP_THROW_UNLESS(pixel_format == "Mono16" || pixel_format == "Mono8", "camera.source.pixel_format: camera '",
                       uri, "': '", pixel_format, "' is not supported (Mono16 or Mono8)");
  ARCLOOP_THROW_UNLESS(roi.empty() || (roi.size() == 4 && roi[0] >= 0 && roi[1] >= 0 && roi[2] > 0 && roi[3] > 0),
                       "camera.source.roi: camera '", uri, "': expected [x, y, width, height] with x, y >= 0 and "
                       "width, height > 0, or [] for the full sensor");
  ARCLOOP_THROW_UNLESS(packet_size >= 0 && packet_size <= 65535, "camera.source.packet_size: camera '", uri,
                       "': ", packet_size, " bytes is out of 0..65535");
  ARCLOOP_THROW_UNLESS(timeout_s > 0 && std::isfinite(timeout_s), "camera.source.timeout_s: camera '", uri,
                       "': must be > 0 s, got ", timeout_s);
  ARCLOOP_THROW_UNLESS(open_timeout_s >= 0 && std::isfinite(open_timeout_s), "camera.source.open_timeout_s: camera '",
                       uri, "': must be >= 0 s, got ", open_timeout_s);
  ARCLOOP_THROW_UNLESS(std::isfinite(fps), "camera.source.fps: camera '", uri, "': not finite");
  ARCLOOP_THROW_UNLESS(stream_nice >= -20 && stream_nice <= 19, "camera.source.stream_nice: camera '", uri,
                       "': must be in -20..19, got ", stream_nice);
  ARCLOOP_THROW_UNLESS(n_buffers >= 2 && n_buffers <= 1024, "camera.source.n_buffers: camera '", uri,
                       "': must be in 2..1024, got ", n_buffers);
  ARCLOOP_THROW_UNLESS(reconnect_delay_s >= 0, "genicam reconnect_delay_s must be >= 0, got ", reconnect_delay_s);
  ARCLOOP_THROW_UNLESS(max_clock_drift >= 0 && max_clock_drift < 0.01, "genicam max_clock_drift must be in [0, 0.01), got ",
                       max_clock_drift);
}

// ---- clock ---------------------------------------------------------------------------

CameraClockMapper::CameraClockMapper(double max_drift) : max_drift_(max_drift) {}

void CameraClockMapper::Reset() { started_ = false; }

double CameraClockMapper::Map(std::int64_t t_camera_ns, double t_arrival_s) {
  if (started_ && t_camera_ns >= last_camera_ns_) {
    const double camera_s = static_cast<double>(t_camera_ns - t0_camera_ns_) * 1e-9;
    const double sample = t_arrival_s - camera_s;
    const double risen = offset_s_ + max_drift_ * std::max(0.0, t_arrival_s - last_arrival_s_);
    if (sample <= risen + kClockJumpS) {
      offset_s_ = std::min(sample, risen);
      last_camera_ns_ = t_camera_ns;
      last_arrival_s_ = t_arrival_s;
      return camera_s + offset_s_;
    }
  }
  if (started_) ++restarts_;
  started_ = true;
  t0_camera_ns_ = t_camera_ns;
  last_camera_ns_ = t_camera_ns;
  last_arrival_s_ = t_arrival_s;
  offset_s_ = t_arrival_s;
  return t_arrival_s;
}

// ---- GVCP probe ----------------------------------------------------------------------

bool GvcpAnswers(const std::string& ipv4, double timeout_s) {
  in_addr device{};
  if (!ParseIpv4(ipv4, &device)) return false;
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return false;
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(kGvcpPort);
  to.sin_addr = device;
  // GVCP READREG_CMD of bootstrap register 0x0000 (Version): key 0x42, flags 0x01 (ack required),
  // command 0x0080, length 4, request id; then the 32-bit address (big endian throughout).
  static std::atomic<std::uint16_t> next_id{0x4100};
  std::uint16_t id = next_id.fetch_add(1);
  if (id == 0) id = next_id.fetch_add(1);
  const std::uint8_t cmd[12] = {0x42, 0x01, 0x00, 0x80, 0x00, 0x04, static_cast<std::uint8_t>(id >> 8),
                                static_cast<std::uint8_t>(id & 0xFF), 0, 0, 0, 0};
  bool answered = false;
  if (::sendto(fd, cmd, sizeof cmd, 0, reinterpret_cast<const sockaddr*>(&to), sizeof to) == sizeof cmd) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (!answered) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) break;
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) break;
      std::uint8_t ack[64];
      sockaddr_in from{};
      socklen_t len = sizeof from;
      const ssize_t n = ::recvfrom(fd, ack, sizeof ack, 0, reinterpret_cast<sockaddr*>(&from), &len);
      // READREG_ACK: status (2), command 0x0081, length, ack id = our request id.
      answered = n >= 8 && from.sin_addr.s_addr == device.s_addr && ack[2] == 0x00 && ack[3] == 0x81 &&
                 ack[6] == cmd[6] && ack[7] == cmd[7];
    }
  }
  ::close(fd);
  return answered;
}

// ---- the source ------------------------------------------------------------------------

struct GenicamSource::Impl {
  Impl(const GenicamSourceOptions& o, FrameQueue& q) : options(o), queue(q), clock(o.max_clock_drift) {}

  GenicamSourceOptions options;
  FrameQueue& queue;
  bool by_address{false};
  in_addr address{};

  // Aravis objects of the current connection (acquisition thread only, after the first open).
  ArvDevice* device{nullptr};
  ArvCamera* camera{nullptr};
  ArvStream* stream{nullptr};
  gulong control_lost_handler{0};
  ArvPixelFormat pixel_format{0};  // asked and read back
  int bytes_per_pixel{2};
  int cv_type{CV_16UC1};

  // Per-frame state (acquisition thread only).
  CameraClockMapper clock;
  std::int64_t index{0};
  bool have_frame_id{false};
  std::uint64_t last_frame_id{0};
  double last_frame_s{0.0};       // host time of the last buffer (of any status)
  bool wrong_format_logged{false};
  std::atomic<ArvPixelFormat> last_wrong_format{0};
  std::atomic<int> last_bad_status{ARV_BUFFER_STATUS_SUCCESS};

  // Gap state (acquisition thread only).
  double gap_started_s{0.0};
  double next_open_s{0.0};
  double last_open_log_s{-1e9};

  std::atomic<bool> control_lost{false};
  std::atomic<bool> is_connected{false};
  std::atomic<bool> stop{false};
  std::atomic<long> frames{0}, errors{0}, gaps{0}, incomplete{0}, wrong_format{0}, bad_image{0}, missed{0},
      reconnects{0}, failed_opens{0};
  std::atomic<double> gap_s{0.0};
  std::atomic<double> clock_offset_s{0.0};
  std::atomic<double> handover_s{0.0};

  mutable std::mutex text_mu;  // guards the strings below (never taken on the per-frame path)
  std::string name;
  std::string error_text;
  nlohmann::json stream_info;

  std::thread thread;
  // Releasing a device that no longer answers blocks in Aravis's GVCP retries (about 2.5 s per
  // transaction: leave control, stream channel reset): done on a releaser thread so the acquisition
  // thread goes on trying to reconnect. Joined by Stop().
  struct Releaser {
    std::thread thread;
    std::shared_ptr<std::atomic<bool>> done;
  };
  std::vector<Releaser> releasers;

  std::string Name() const {
    std::lock_guard<std::mutex> lock(text_mu);
    return name;
  }
  void SetError(const std::string& e) {
    std::lock_guard<std::mutex> lock(text_mu);
    error_text = e;
  }

  static void OnControlLost(ArvDevice* /*device*/, gpointer self) {
    static_cast<Impl*>(self)->control_lost.store(true);
  }

  // Aravis's stream thread (the one that reads the camera's packets from the socket) starts: raise
  // its priority (options.stream_nice). Starved for longer than its socket buffer lasts (at most
  // net.core.rmem_max bytes of frames), it loses whole frames; the kernel counts them as UDP
  // RcvbufErrors. Needs CAP_SYS_NICE (or an RLIMIT_NICE that allows it): otherwise the thread keeps
  // the process's priority and stream_priority says so.
  std::atomic<int> stream_priority_errno{-1};  // -1: not yet started, 0: raised, else the errno
  static void OnStreamEvent(void* self, ArvStreamCallbackType type, ArvBuffer* /*buffer*/) {
    if (type != ARV_STREAM_CALLBACK_TYPE_INIT) return;
    Impl* impl = static_cast<Impl*>(self);
    if (impl->options.stream_nice == 0) {
      impl->stream_priority_errno.store(0);
      return;
    }
    const int rc = ::setpriority(PRIO_PROCESS, static_cast<id_t>(::syscall(SYS_gettid)), impl->options.stream_nice);
    impl->stream_priority_errno.store(rc == 0 ? 0 : errno);
  }

  // Opens and configures the camera and starts the acquisition. False with *error naming the
  // device and what failed; nothing is left open then. Not real time.
  bool Open(std::string* error);
  // Releases the camera. `alive`: the device still answers, so stop its acquisition first.
  void Close(bool alive);
  void Run();
  // Real time: one completed buffer.
  void OnBuffer(ArvBuffer* buffer, double arrival_s);
  void BeginGap(double now, const char* reason);
  void TryReopen(double now);
};

bool GenicamSource::Impl::Open(std::string* error) {
  const std::string& uri = options.uri;
  GError* err = nullptr;
  std::string where = "camera '" + uri + "'";
  auto fail = [&](const std::string& what) {
    *error = where + ": " + what;
    Close(true);
    return false;
  };

  if (by_address) {
    // Unicast only: probe the address, then open the device at it from the routed host address.
    if (!GvcpAnswers(uri, 0.25)) return fail("no GigE Vision device answers at " + uri + ":3956 (GVCP)");
    in_addr local{};
    std::string route_error;
    if (!InterfaceAddressFor(address, &local, &route_error)) return fail(route_error);
    GInetAddress* local_address = g_inet_address_new_from_string(Ipv4String(local).c_str());
    GInetAddress* device_address = g_inet_address_new_from_string(uri.c_str());
    device = arv_gv_device_new(local_address, device_address, &err);
    g_object_unref(local_address);
    g_object_unref(device_address);
  } else {
    // A device id: Aravis's discovery (broadcast on every interface, see the header).
    device = arv_open_device(uri.c_str(), &err);
  }
  if (device == nullptr) return fail("cannot open the device: " + TakeMessage(err));
  control_lost.store(false);
  control_lost_handler = g_signal_connect(device, "control-lost", reinterpret_cast<GCallback>(&Impl::OnControlLost), this);

  camera = arv_camera_new_with_device(device, &err);
  if (camera == nullptr) return fail("cannot open the camera: " + TakeMessage(err));
  {
    auto text = [](const char* s) { return std::string(s != nullptr ? s : "?"); };
    const std::string vendor = text(arv_camera_get_vendor_name(camera, nullptr));
    const std::string model = text(arv_camera_get_model_name(camera, nullptr));
    const std::string serial = text(arv_camera_get_device_serial_number(camera, nullptr));
    std::lock_guard<std::mutex> lock(text_mu);
    name = vendor + " " + model + " " + serial + " (" + uri + ")";
    where = "camera " + name;
  }

  // Pixel format: set, then read back (a camera that silently keeps another format is refused).
  const ArvPixelFormat wanted = options.pixel_format == "Mono8" ? ARV_PIXEL_FORMAT_MONO_8 : ARV_PIXEL_FORMAT_MONO_16;
  arv_camera_set_pixel_format_from_string(camera, options.pixel_format.c_str(), &err);
  ArvPixelFormat got = 0;
  std::string set_error;
  if (err != nullptr) set_error = TakeMessage(err);
  else got = arv_camera_get_pixel_format(camera, &err);
  if (err != nullptr) set_error = TakeMessage(err);
  if (!set_error.empty() || got != wanted) {
    std::string offered;
    guint n = 0;
    const char** formats = arv_camera_dup_available_pixel_formats_as_strings(camera, &n, nullptr);
    for (guint i = 0; formats != nullptr && i < n; ++i) offered += std::string(i ? ", " : "") + formats[i];
    g_free(formats);
    const char* current = arv_camera_get_pixel_format_as_string(camera, nullptr);
    std::ostringstream os;
    os << "cannot stream PixelFormat " << options.pixel_format << ": ";
    if (!set_error.empty()) os << set_error;
    else os << "the camera reports " << (current != nullptr ? current : "?") << " after setting it";
    os << " (the camera offers: " << (offered.empty() ? "?" : offered) << "; arcloop takes Mono16 or Mono8)";
    return fail(os.str());
  }
  pixel_format = wanted;
  bytes_per_pixel = wanted == ARV_PIXEL_FORMAT_MONO_8 ? 1 : 2;
  cv_type = wanted == ARV_PIXEL_FORMAT_MONO_8 ? CV_8UC1 : CV_16UC1;

  // Region of interest (px); [] = the full sensor.
  gint sensor_w = 0, sensor_h = 0;
  arv_camera_get_sensor_size(camera, &sensor_w, &sensor_h, &err);
  if (err != nullptr) return fail("cannot read the sensor size: " + TakeMessage(err));
  std::vector<int> roi = options.roi;
  if (roi.empty()) roi = {0, 0, sensor_w, sensor_h};
  if (roi[0] + roi[2] > sensor_w || roi[1] + roi[3] > sensor_h) {
    std::ostringstream os;
    os << "camera.source.roi [" << roi[0] << ", " << roi[1] << ", " << roi[2] << ", " << roi[3]
       << "] does not fit the " << sensor_w << "x" << sensor_h << " sensor";
    return fail(os.str());
  }
  arv_camera_set_region(camera, roi[0], roi[1], roi[2], roi[3], &err);
  if (err != nullptr) return fail("cannot set the region of interest: " + TakeMessage(err));
  gint x = 0, y = 0, w = 0, h = 0;
  arv_camera_get_region(camera, &x, &y, &w, &h, &err);
  if (err != nullptr) return fail("cannot read the region of interest back: " + TakeMessage(err));
  if (x != roi[0] || y != roi[1] || w != roi[2] || h != roi[3]) {
    std::ostringstream os;
    os << "camera.source.roi [" << roi[0] << ", " << roi[1] << ", " << roi[2] << ", " << roi[3]
       << "] not taken: the camera has [" << x << ", " << y << ", " << w << ", " << h << "]";
    return fail(os.str());
  }

  // Frame rate (frames/s).
  double fps = 0.0;
  if (options.fps > 0 && arv_camera_is_frame_rate_available(camera, nullptr)) {
    arv_camera_set_frame_rate(camera, options.fps, &err);
    if (err != nullptr) {
      double lo = 0, hi = 0;
      arv_camera_get_frame_rate_bounds(camera, &lo, &hi, nullptr);
      std::ostringstream os;
      os << "cannot set AcquisitionFrameRate " << options.fps << " (camera.source.fps; bounds " << lo << ".." << hi
         << "): " << TakeMessage(err);
      return fail(os.str());
    }
  }
  if (arv_camera_is_frame_rate_available(camera, nullptr)) fps = arv_camera_get_frame_rate(camera, nullptr);
  if (options.fps > 0 && fps > 0 && std::abs(fps - options.fps) > 0.01 * options.fps)
    Log(LogLevel::kWarning, where, ": asked ", options.fps, " frames/s, the camera runs ", fps);

  // Packet size (bytes).
  guint packet_size = 0;
  if (arv_camera_is_gv_device(camera)) {
    if (options.packet_size > 0) {
      arv_camera_gv_set_packet_size(camera, options.packet_size, &err);
      if (err != nullptr) return fail("cannot set the packet size " + std::to_string(options.packet_size) +
                                      " (camera.source.packet_size): " + TakeMessage(err));
    } else {
      arv_camera_gv_auto_packet_size(camera, &err);
      if (err != nullptr) Log(LogLevel::kWarning, where, ": packet size negotiation failed (", TakeMessage(err),
                              "); keeping the camera's");
    }
    packet_size = arv_camera_gv_get_packet_size(camera, nullptr);
  }

  arv_camera_set_acquisition_mode(camera, ARV_ACQUISITION_MODE_CONTINUOUS, &err);
  if (err != nullptr) return fail("cannot set AcquisitionMode Continuous: " + TakeMessage(err));
  const guint payload = arv_camera_get_payload(camera, &err);
  if (err != nullptr) return fail("cannot read PayloadSize: " + TakeMessage(err));
  if (payload < static_cast<guint>(w) * static_cast<guint>(h) * static_cast<guint>(bytes_per_pixel))
    return fail("PayloadSize " + std::to_string(payload) + " bytes is smaller than a " + std::to_string(w) + "x" +
                std::to_string(h) + " " + options.pixel_format + " image");

  if (!options.packet_socket && arv_camera_is_gv_device(camera))
    arv_camera_gv_set_stream_options(camera, ARV_GV_STREAM_OPTION_PACKET_SOCKET_DISABLED);
  stream = arv_camera_create_stream(camera, &Impl::OnStreamEvent, this, &err);
  if (stream == nullptr) return fail("cannot create the stream: " + TakeMessage(err));
  if (ARV_IS_GV_STREAM(stream)) {
    // Room for every buffer's frame in the socket (Aravis's "auto" gives one frame's): without a
    // packet socket, a receive thread delayed by one frame period would lose packets. The kernel caps
    // it at net.core.rmem_max.
    g_object_set(stream, "socket-buffer", ARV_GV_STREAM_SOCKET_BUFFER_FIXED, "socket-buffer-size",
                 static_cast<gint>(std::min<guint64>(static_cast<guint64>(payload) * options.n_buffers, 1u << 30)),
                 nullptr);
  }
  for (int i = 0; i < options.n_buffers; ++i) arv_stream_push_buffer(stream, arv_buffer_new_allocate(payload));
  arv_camera_start_acquisition(camera, &err);
  if (err != nullptr) return fail("cannot start the acquisition: " + TakeMessage(err));

  // A new connection: the camera clock and its frame counter may have restarted.
  clock.Reset();
  have_frame_id = false;
  wrong_format_logged = false;
  last_frame_s = SteadySeconds();
  {
    std::lock_guard<std::mutex> lock(text_mu);
    stream_info = {{"pixel_format", options.pixel_format},
                   {"width", w},
                   {"height", h},
                   {"offset_x", x},
                   {"offset_y", y},
                   {"fps", fps},
                   {"packet_size", packet_size},
                   {"payload", payload},
                   {"sensor", {sensor_w, sensor_h}}};
  }
  is_connected.store(true);
  return true;
}

void GenicamSource::Impl::Close(bool alive) {
  is_connected.store(false);
  if (camera != nullptr && stream != nullptr && alive) arv_camera_stop_acquisition(camera, nullptr);
  if (device != nullptr && control_lost_handler != 0) g_signal_handler_disconnect(device, control_lost_handler);
  control_lost_handler = 0;
  // Unref order: the stream (stops Aravis's stream thread, frees its buffers), the camera, the
  // device (leaves control of the camera).
  auto release = [](ArvStream* s, ArvCamera* c, ArvDevice* d) {
    if (s != nullptr) g_object_unref(s);
    if (c != nullptr) g_object_unref(c);
    if (d != nullptr) g_object_unref(d);
  };
  if (alive) {
    release(stream, camera, device);
  } else if (stream != nullptr || camera != nullptr || device != nullptr) {
    releasers.erase(std::remove_if(releasers.begin(), releasers.end(),
                                   [](Releaser& r) {
                                     if (!r.done->load()) return false;
                                     r.thread.join();
                                     return true;
                                   }),
                    releasers.end());
    auto done = std::make_shared<std::atomic<bool>>(false);
    releasers.push_back({std::thread([release, s = stream, c = camera, d = device, done] {
                           release(s, c, d);
                           done->store(true);
                         }),
                         done});
  }
  stream = nullptr;
  camera = nullptr;
  device = nullptr;
}

void GenicamSource::Impl::OnBuffer(ArvBuffer* buffer, double arrival_s) {
  last_frame_s = arrival_s;  // the link is alive, whatever the buffer holds
  const ArvBufferStatus status = arv_buffer_get_status(buffer);
  if (status != ARV_BUFFER_STATUS_SUCCESS) {
    last_bad_status.store(status, std::memory_order_relaxed);
    incomplete.fetch_add(1, std::memory_order_relaxed);
    errors.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  const ArvBufferPayloadType type = arv_buffer_get_payload_type(buffer);
  if (type != ARV_BUFFER_PAYLOAD_TYPE_IMAGE) {
    bad_image.fetch_add(1, std::memory_order_relaxed);
    errors.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  const ArvPixelFormat format = arv_buffer_get_image_pixel_format(buffer);
  if (format != pixel_format) {
    last_wrong_format.store(format, std::memory_order_relaxed);
    wrong_format.fetch_add(1, std::memory_order_relaxed);
    errors.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  const gint w = arv_buffer_get_image_width(buffer);
  const gint h = arv_buffer_get_image_height(buffer);
  gint x_padding = 0, y_padding = 0;
  arv_buffer_get_image_padding(buffer, &x_padding, &y_padding);
  size_t size = 0;
  const void* data = arv_buffer_get_image_data(buffer, &size);
  const size_t row = static_cast<size_t>(std::max(w, 0)) * static_cast<size_t>(bytes_per_pixel);
  const size_t step = row + static_cast<size_t>(std::max(x_padding, 0));
  if (w <= 0 || h <= 0 || data == nullptr || size < step * static_cast<size_t>(h - 1) + row) {
    bad_image.fetch_add(1, std::memory_order_relaxed);
    errors.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  const std::uint64_t frame_id = arv_buffer_get_frame_id(buffer);
  if (have_frame_id) missed.fetch_add(FrameIdGap(last_frame_id, frame_id), std::memory_order_relaxed);
  have_frame_id = true;
  last_frame_id = frame_id;

  const guint64 t_camera_ns = arv_buffer_get_timestamp(buffer);
  const double t = t_camera_ns != 0 ? clock.Map(static_cast<std::int64_t>(t_camera_ns), arrival_s) : arrival_s;
  clock_offset_s.store(clock.offset_s(), std::memory_order_relaxed);
  // A header over Aravis's buffer (no allocation); Push copies the pixels into a queue slot.
  const cv::Mat view(h, w, cv_type, const_cast<void*>(data), step);
  // Counted before it is pushed: a consumer that has the frame sees it counted (frames() >= frames taken).
  frames.fetch_add(1, std::memory_order_relaxed);
  queue.Push(view, t, index++);
}

void GenicamSource::Impl::BeginGap(double now, const char* reason) {
  is_connected.store(false);
  gaps.fetch_add(1);
  errors.fetch_add(1);
  gap_started_s = last_frame_s;
  const bool alive = by_address && GvcpAnswers(options.uri, 0.1);
  const long bad = incomplete.load();
  Log(LogLevel::kWarning, "camera ", Name(), ": ", reason, " (", now - last_frame_s, " s since the last frame, "
      "camera.source.timeout_s ", options.timeout_s, "): gap ", gaps.load(), ", reconnecting",
      bad > 0 ? std::string("; incomplete buffers so far: ") + std::to_string(bad) + ", the last one " +
                    StatusName(static_cast<ArvBufferStatus>(last_bad_status.load()))
              : std::string());
  SetError(std::string(reason));
  Close(alive);
  next_open_s = now;
  last_open_log_s = -1e9;
}

void GenicamSource::Impl::TryReopen(double now) {
  if (now < next_open_s) {
    std::this_thread::sleep_for(std::chrono::duration<double>(std::min(kPopSliceS, next_open_s - now)));
    return;
  }
  std::string error;
  if (Open(&error)) {
    const double opened = SteadySeconds();
    const double length = opened - gap_started_s;
    gap_s.store(gap_s.load() + length);
    reconnects.fetch_add(1);
    Log(LogLevel::kInfo, "camera ", Name(), ": reconnected after gap ", gaps.load(), " (", length, " s)");
    return;
  }
  failed_opens.fetch_add(1);
  SetError(error);
  if (now - last_open_log_s >= kReopenLogPeriodS) {
    Log(LogLevel::kWarning, error, " (gap ", gaps.load(), ", ", now - gap_started_s, " s; retrying every ",
        options.reconnect_delay_s, " s)");
    last_open_log_s = now;
  }
  next_open_s = SteadySeconds() + options.reconnect_delay_s;
}

void GenicamSource::Impl::Run() {
  pthread_setname_np(pthread_self(), "arcloop-gige");
  const guint64 slice_us = static_cast<guint64>(std::min(kPopSliceS, options.timeout_s) * 1e6);
  while (!stop.load()) {
    if (!is_connected.load()) {
      TryReopen(SteadySeconds());
      continue;
    }
    ArvBuffer* buffer = arv_stream_timeout_pop_buffer(stream, slice_us);
    const double now = SteadySeconds();
    if (buffer != nullptr) {
      OnBuffer(buffer, now);
      arv_stream_push_buffer(stream, buffer);
      handover_s.store(handover_s.load(std::memory_order_relaxed) + (SteadySeconds() - now),
                       std::memory_order_relaxed);
      if (!wrong_format_logged && wrong_format.load(std::memory_order_relaxed) > 0 &&
          last_wrong_format.load(std::memory_order_relaxed) != 0) {
        wrong_format_logged = true;
        const ArvPixelFormat f = last_wrong_format.load();
        std::ostringstream os;
        os << "camera " << Name() << ": streams pixel format 0x" << std::hex << f << std::dec << " ("
           << (f == ARV_PIXEL_FORMAT_MONO_8 ? "Mono8" : f == ARV_PIXEL_FORMAT_MONO_16 ? "Mono16" : "not Mono8/Mono16")
           << ") while " << options.pixel_format << " was set: its frames are counted as errors, not used";
        Log(LogLevel::kError, os.str());
        SetError(os.str());
      }
      continue;
    }
    if (control_lost.load()) BeginGap(now, "control of the camera lost (heartbeat)");
    else if (now - last_frame_s > options.timeout_s) BeginGap(now, "no frame");
  }
  Close(is_connected.load() && (!by_address || GvcpAnswers(options.uri, 0.1)));
}

GenicamSource::GenicamSource(const GenicamSourceOptions& options, FrameQueue& queue)
    : impl_(std::make_unique<Impl>(options, queue)) {
  options.Validate();
  impl_->by_address = ParseIpv4(options.uri, &impl_->address);
  {
    std::lock_guard<std::mutex> lock(impl_->text_mu);
    impl_->name = options.uri;
  }
  if (!impl_->by_address)
    Log(LogLevel::kWarning, "camera '", options.uri, "': not an IPv4 address, so Aravis finds it by GVCP discovery, "
        "which broadcasts on every network interface; give camera.source.uri the camera's address to avoid it");
  std::string error;
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::duration<double>(options.open_timeout_s);
  int attempts = 1;
  while (!impl_->Open(&error)) {
    if (std::chrono::steady_clock::now() >= give_up)
      throw std::runtime_error(attempts > 1 ? error + " (" + std::to_string(attempts) + " attempts in " +
                                                  std::to_string(options.open_timeout_s) + " s)"
                                            : error);
    if (attempts == 1)
      Log(LogLevel::kInfo, "camera '", options.uri, "': not there yet (", error, "); retrying for ",
          options.open_timeout_s, " s");
    std::this_thread::sleep_for(std::chrono::duration<double>(std::max(0.05, options.reconnect_delay_s)));
    ++attempts;
  }
  Log(LogLevel::kInfo, "camera ", device(), ": ", info().dump());
  impl_->thread = std::thread([this] { impl_->Run(); });
}

GenicamSource::~GenicamSource() { Stop(); }

void GenicamSource::Stop() {
  impl_->stop.store(true);
  if (impl_->thread.joinable()) impl_->thread.join();
  for (auto& r : impl_->releasers) r.thread.join();
  impl_->releasers.clear();
}

long GenicamSource::frames() const { return impl_->frames.load(); }
long GenicamSource::errors() const { return impl_->errors.load(); }
long GenicamSource::gaps() const { return impl_->gaps.load(); }
bool GenicamSource::connected() const { return impl_->is_connected.load(); }

GenicamStats GenicamSource::stats() const {
  GenicamStats s;
  s.frames = impl_->frames.load();
  s.errors = impl_->errors.load();
  s.gaps = impl_->gaps.load();
  s.incomplete = impl_->incomplete.load();
  s.wrong_format = impl_->wrong_format.load();
  s.bad_image = impl_->bad_image.load();
  s.missed = impl_->missed.load();
  s.reconnects = impl_->reconnects.load();
  s.failed_opens = impl_->failed_opens.load();
  s.gap_s = impl_->gap_s.load();
  s.clock_offset_s = impl_->clock_offset_s.load();
  s.handover_s = impl_->handover_s.load();
  return s;
}

std::string GenicamSource::device() const { return impl_->Name(); }

nlohmann::json GenicamSource::info() const {
  nlohmann::json j;
  {
    std::lock_guard<std::mutex> lock(impl_->text_mu);
    j = impl_->stream_info;
  }
  const int e = impl_->stream_priority_errno.load();
  j["stream_nice"] = impl_->options.stream_nice;
  j["stream_priority"] = e < 0 ? std::string("not started") : e == 0 ? std::string("ok") : std::string(std::strerror(e));
  return j;
}

std::string GenicamSource::last_error() const {
  std::lock_guard<std::mutex> lock(impl_->text_mu);
  return impl_->error_text;
}

std::unique_ptr<GenicamSource> OpenGenicamSource(const GenicamSourceOptions& options, FrameQueue& queue) {
  return std::make_unique<GenicamSource>(options, queue);
}

}  // namespace arcloop::daemon
