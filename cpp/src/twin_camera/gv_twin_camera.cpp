#include "arcloop/twin_camera/gv_twin_camera.h"

#include <arpa/inet.h>
#include <dirent.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>
#include <unistd.h>

#include <arv.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <vector>

#include "arcloop/twin_camera/gvsp_packet.h"
#include "arcloop/util/throw.h"

namespace arcloop::twin_camera {

namespace {

constexpr std::uint16_t kGvcpPort = 3956;          // GigE Vision control port (ARV_GVCP_PORT)
constexpr std::uint32_t kMinPacketSize = 576;      // smallest GevSCPSPacketSize served (bytes)
constexpr std::uint32_t kMaxPacketSize = 65500;    // largest (a UDP datagram on loopback)
constexpr std::size_t kSendBatch = 256;            // packets per sendmmsg call at most
constexpr std::size_t kPacedBatchBytes = 32 * 1024;  // a paced burst (bytes of packets)
constexpr std::size_t kEthernetOverhead = 38;      // preamble 8, header 14, FCS 4, gap 12 (bytes)
constexpr std::uint32_t kGvbsStreamChannel0PacketDelay = 0x0d08;  // SCPD0, in timestamp ticks (ns here)

std::int64_t MonotonicNs() {
  timespec t{};
  clock_gettime(CLOCK_MONOTONIC, &t);
  return static_cast<std::int64_t>(t.tv_sec) * 1000000000 + t.tv_nsec;
}

void SleepUntil(std::int64_t t_ns) {
  timespec t{static_cast<time_t>(t_ns / 1000000000), static_cast<long>(t_ns % 1000000000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, nullptr) == EINTR) {
  }
}

// The GenICam registers a client's writes are moved to (free memory of the fake camera, below the
// 0x10000 it maps; the bootstrap registers end at 0x0d40 for one stream channel).
struct Relocation {
  const char* from;
  const char* to;
};
constexpr Relocation kRelocations[] = {
    {"<Address>0x300</Address>", "<Address>0xa300</Address>"},  // TriggerMode
    {"<Address>0x304</Address>", "<Address>0xa304</Address>"},  // TriggerSource
    {"<Address>0x308</Address>", "<Address>0xa308</Address>"},  // TriggerActivation
    {"<Address>0x30c</Address>", "<Address>0xa30c</Address>"},  // TriggerSoftware
    {"<Address>0x138</Address>", "<Address>0xa138</Address>"},  // AcquisitionFramePeriod
};
constexpr std::uint32_t kScratchTriggerMode = 0xa300;
constexpr std::uint32_t kScratchTriggerSource = 0xa304;
constexpr std::uint32_t kScratchFramePeriodUs = 0xa138;

bool IsLoopback(std::uint32_t ip_host_order) { return (ip_host_order >> 24) == 127; }

/// Aravis's fake-camera GenICam XML with the trigger and frame-rate registers moved (see the header).
std::string PatchedGenicamXml() {
  ArvFakeCamera* probe = arv_fake_camera_new("probe");
  if (probe == nullptr) throw std::runtime_error("twin GV camera: Aravis could not create a fake camera");
  std::size_t size = 0;
  const char* xml = arv_fake_camera_get_genicam_xml(probe, &size);
  std::string text = xml != nullptr ? std::string(xml, size) : std::string();
  g_object_unref(probe);
  for (const Relocation& r : kRelocations) {
    const std::size_t at = text.find(r.from);
    if (at == std::string::npos || text.find(r.from, at + 1) != std::string::npos)
      throw std::runtime_error(std::string("twin GV camera: the GenICam XML of Aravis ") + AravisVersion() +
                               "'s fake camera does not hold " + r.from + " exactly once (another layout?)");
    text.replace(at, std::strlen(r.from), r.to);
  }
  return text;
}

/// Writes `text` to a new temporary file; returns its path.
std::string WriteTemp(const std::string& text) {
  const char* dir = std::getenv("TMPDIR");
  std::string path = std::string(dir != nullptr && *dir != '\0' ? dir : "/tmp") + "/arcloop-gv-camera-XXXXXX";
  std::vector<char> name(path.begin(), path.end());
  name.push_back('\0');
  const int fd = mkstemp(name.data());
  if (fd < 0)
    throw std::runtime_error(std::string("twin GV camera: cannot create a temporary file: ") + std::strerror(errno));
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      ::close(fd);
      ::unlink(name.data());
      throw std::runtime_error("twin GV camera: cannot write the GenICam XML to a temporary file");
    }
    done += static_cast<std::size_t>(n);
  }
  ::close(fd);
  return std::string(name.data());
}

/// Binds a UDP socket on address:port; returns it or -1 (errno set).
int BindUdp(std::uint32_t ip_host_order, std::uint16_t port, int flags = 0) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC | flags, 0);
  if (fd < 0) return -1;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(ip_host_order);
  a.sin_port = htons(port);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    const int e = errno;
    ::close(fd);
    errno = e;
    return -1;
  }
  return fd;
}

/// Replaces every IPv4 UDP socket of this process bound to port `port` on a non-loopback address with a
/// socket on 127.0.0.1 that never receives (same descriptor number, non-blocking like the GSocket it
/// replaces: Aravis's thread reads every socket after each poll). Returns how many it replaced.
int ReplaceNonLoopbackSockets(std::uint16_t port) {
  int replaced = 0;
  DIR* dir = ::opendir("/proc/self/fd");
  if (dir == nullptr) return 0;
  std::vector<int> fds;
  while (dirent* e = ::readdir(dir)) {
    char* end = nullptr;
    const long fd = std::strtol(e->d_name, &end, 10);
    if (end != e->d_name && *end == '\0') fds.push_back(static_cast<int>(fd));
  }
  ::closedir(dir);
  for (int fd : fds) {
    int domain = 0, type = 0;
    socklen_t len = sizeof domain;
    if (::getsockopt(fd, SOL_SOCKET, SO_DOMAIN, &domain, &len) != 0 || domain != AF_INET) continue;
    len = sizeof type;
    if (::getsockopt(fd, SOL_SOCKET, SO_TYPE, &type, &len) != 0 || type != SOCK_DGRAM) continue;
    sockaddr_in a{};
    len = sizeof a;
    if (::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) continue;
    if (ntohs(a.sin_port) != port || IsLoopback(ntohl(a.sin_addr.s_addr))) continue;
    const int quiet = BindUdp(INADDR_LOOPBACK, 0, SOCK_NONBLOCK);
    if (quiet < 0) continue;
    if (::dup3(quiet, fd, O_CLOEXEC) == fd) ++replaced;
    ::close(quiet);
  }
  return replaced;
}

}  // namespace

const char* AravisVersion() { return ARAVIS_VERSION; }

const char* ToString(GvSendResult result) {
  switch (result) {
    case GvSendResult::kSent: return "sent";
    case GvSendResult::kNoClient: return "no client streaming";
    case GvSendResult::kRepeated: return "frame index not above the last one";
    case GvSendResult::kBadFrame: return "frame of the wrong size or type";
    case GvSendResult::kNotServable: return "region, pixel format, binning or packet size not servable";
    case GvSendResult::kNotLoopback: return "stream destination not on loopback";
    case GvSendResult::kSendFailed: return "the socket refused the packets";
  }
  return "unknown";
}

struct GvTwinCamera::Impl {
  ArvGvFakeCamera* gv = nullptr;
  ArvFakeCamera* fake = nullptr;
  int sock = -1;
  std::uint32_t address = 0;           // host byte order
  std::vector<std::uint8_t> image;     // the frame as streamed (region, format), W x H x 2 bytes
  std::vector<std::uint8_t> headers;   // leader, payload headers, trailer
  std::vector<iovec> iov;              // 2 per packet
  std::vector<mmsghdr> msgs;           // 1 per packet
  sockaddr_in destination{};

  std::uint32_t Reg(std::uint32_t address_) const {
    guint32 v = 0;
    arv_fake_camera_read_register(fake, address_, &v);
    return v;
  }
  void SetReg(std::uint32_t address_, std::uint32_t value) { arv_fake_camera_write_register(fake, address_, value); }

  ~Impl() {
    if (gv != nullptr) g_object_unref(gv);  // joins its thread, closes its sockets
    if (sock >= 0) ::close(sock);
  }
};

GvTwinCamera::GvTwinCamera(const GvTwinCameraConfig& config) : config_(config), impl_(std::make_unique<Impl>()) {
  in_addr a{};
  ARCLOOP_THROW_UNLESS(inet_pton(AF_INET, config.address.c_str(), &a) == 1,
                       "twin GV camera: address '", config.address, "' is not an IPv4 address");
  impl_->address = ntohl(a.s_addr);
  ARCLOOP_THROW_UNLESS(IsLoopback(impl_->address), "twin GV camera: address ", config.address,
                       " is not a loopback address (127.x.x.x): the twin camera serves loopback only");
  ARCLOOP_THROW_UNLESS(!config.serial.empty() && config.serial.size() < 16, "twin GV camera: serial '",
                       config.serial, "' must have 1..15 characters");
  ARCLOOP_THROW_UNLESS(config.width >= 1 && config.width <= 65535 && config.height >= 1 && config.height <= 65535,
                       "twin GV camera: sensor size ", config.width, "x", config.height, " out of 1..65535");
  ARCLOOP_THROW_UNLESS(config.fps > 0.0 && config.fps <= 1000.0, "twin GV camera: fps ", config.fps,
                       " out of (0, 1000]");
  ARCLOOP_THROW_UNLESS(config.link_mbps >= 0.0, "twin GV camera: link rate ", config.link_mbps, " Mbit/s < 0");
  ARCLOOP_THROW_UNLESS(config.packet_size >= kMinPacketSize && config.packet_size <= kMaxPacketSize,
                       "twin GV camera: packet size ", config.packet_size, " out of ", kMinPacketSize, "..",
                       kMaxPacketSize);

  // Say which camera holds the port before Aravis fails with a bare warning.
  const int probe = BindUdp(impl_->address, kGvcpPort);
  if (probe < 0)
    throw std::runtime_error("twin GV camera: cannot bind GVCP " + config.address + ":" + std::to_string(kGvcpPort) +
                             ": " + std::strerror(errno) +
                             " (another GigE Vision camera on this address? GigE Vision fixes the port)");
  ::close(probe);

  const std::string xml_path = WriteTemp(PatchedGenicamXml());
  impl_->gv = arv_gv_fake_camera_new_full(config.address.c_str(), config.serial.c_str(), xml_path.c_str());
  ::unlink(xml_path.c_str());  // read at construction
  if (impl_->gv == nullptr || !arv_gv_fake_camera_is_running(impl_->gv))
    throw std::runtime_error("twin GV camera: Aravis's fake GigE Vision camera did not start on " + config.address +
                             ":" + std::to_string(kGvcpPort) + " (port taken, or no interface with that address)");
  impl_->fake = arv_gv_fake_camera_get_fake_camera(impl_->gv);
  replaced_sockets_ = ReplaceNonLoopbackSockets(kGvcpPort);

  Impl& m = *impl_;
  m.SetReg(kFakeSensorWidth, config.width);
  m.SetReg(kFakeSensorHeight, config.height);
  m.SetReg(kFakeWidth, config.width);
  m.SetReg(kFakeHeight, config.height);
  m.SetReg(kFakeOffsetX, 0);
  m.SetReg(kFakeOffsetY, 0);
  m.SetReg(kFakePixelFormat, kPixelFormatMono16);
  // The fake camera's thread streams in free-running mode (trigger off) or on a software trigger;
  // "trigger on, source Line0" keeps it silent. The client sees the scratch copies.
  m.SetReg(kFakeTriggerMode, 1);
  m.SetReg(kFakeTriggerSource, 0);
  m.SetReg(kFakeTriggerSoftware, 0);
  m.SetReg(kScratchTriggerMode, 0);
  m.SetReg(kScratchTriggerSource, 0);
  m.SetReg(kScratchFramePeriodUs, static_cast<std::uint32_t>(1e6 / config.fps + 0.5));
  m.SetReg(kGvbsTimestampTickFrequencyHigh, 0);
  m.SetReg(kGvbsTimestampTickFrequencyLow, 1000000000u);
  m.SetReg(kGvbsStreamChannel0PacketSize, config.packet_size);

  m.sock = BindUdp(impl_->address, 0);
  if (m.sock < 0)
    throw std::runtime_error("twin GV camera: cannot bind the GVSP socket on " + config.address + ": " +
                             std::strerror(errno));
  const int sndbuf = 4 << 20;
  ::setsockopt(m.sock, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
  sockaddr_in s{};
  socklen_t len = sizeof s;
  ::getsockname(m.sock, reinterpret_cast<sockaddr*>(&s), &len);
  source_port_ = ntohs(s.sin_port);
  m.SetReg(kGvbsStreamChannel0SourcePort, source_port_);

  // Everything the frame path touches, sized once for the smallest packet size served.
  const std::size_t image_bytes = static_cast<std::size_t>(config.width) * config.height * 2;
  const std::size_t max_packets = (image_bytes + GvspDataPerPacket(kMinPacketSize) - 1) /
                                      GvspDataPerPacket(kMinPacketSize) + 2;
  m.image.assign(image_bytes, 0);
  m.headers.assign(kGvspLeaderSize + max_packets * kGvspHeaderSize + kGvspTrailerSize, 0);
  m.iov.assign(2 * max_packets, iovec{});
  m.msgs.assign(max_packets, mmsghdr{});
  m.destination.sin_family = AF_INET;
}

GvTwinCamera::~GvTwinCamera() = default;

GvStreamState GvTwinCamera::stream_state() const {
  const Impl& m = *impl_;
  GvStreamState s;
  s.destination_ip = m.Reg(kGvbsStreamChannel0Address);
  s.destination_port = static_cast<std::uint16_t>(m.Reg(kGvbsStreamChannel0Port) & 0xffff);
  s.packet_size = m.Reg(kGvbsStreamChannel0PacketSize) & 0xffff;
  s.width = m.Reg(kFakeWidth);
  s.height = m.Reg(kFakeHeight);
  s.offset_x = m.Reg(kFakeOffsetX);
  s.offset_y = m.Reg(kFakeOffsetY);
  s.pixel_format = m.Reg(kFakePixelFormat);
  s.streaming = m.Reg(kGvbsControlChannelPrivilege) != 0 && m.Reg(kFakeAcquisition) != 0 &&
                s.destination_ip != 0 && s.destination_port != 0;
  return s;
}

GvSendResult GvTwinCamera::Send(const FrameHeader& header, const cv::Mat& pixels) {
  if (have_index_ && header.frame_index <= last_index_) {
    ++stats_.frames_repeated;
    return GvSendResult::kRepeated;
  }
  if (have_index_) stats_.twin_index_gaps += header.frame_index - last_index_ - 1;
  have_index_ = true;
  last_index_ = header.frame_index;
  ++stats_.frames_received;

  const bool in16 = pixels.type() == CV_16UC1;
  if ((!in16 && pixels.type() != CV_8UC1) || static_cast<std::uint32_t>(pixels.cols) != config_.width ||
      static_cast<std::uint32_t>(pixels.rows) != config_.height || header.timestamp_ns < 0) {
    ++stats_.frames_rejected;
    return GvSendResult::kBadFrame;
  }
  Impl& m = *impl_;
  const GvStreamState s = stream_state();
  if (!s.streaming) {
    ++stats_.frames_without_client;
    return GvSendResult::kNoClient;
  }
  if (!IsLoopback(s.destination_ip)) {
    ++stats_.not_loopback;
    return GvSendResult::kNotLoopback;
  }
  const bool out16 = s.pixel_format == kPixelFormatMono16;
  if ((!out16 && s.pixel_format != kPixelFormatMono8) || s.width == 0 || s.height == 0 ||
      s.offset_x + s.width > config_.width || s.offset_y + s.height > config_.height ||
      m.Reg(kFakeBinningHorizontal) != 1 || m.Reg(kFakeBinningVertical) != 1 || s.packet_size < kMinPacketSize ||
      s.packet_size > kMaxPacketSize) {
    ++stats_.frames_rejected;
    return GvSendResult::kNotServable;
  }

  // The image as streamed: the region, in the client's pixel format (Mono8: the counts' high byte).
  const std::size_t out_bpp = out16 ? 2 : 1;
  const std::size_t bytes = static_cast<std::size_t>(s.width) * s.height * out_bpp;
  const std::uint8_t* data = nullptr;
  const bool whole = s.offset_x == 0 && s.offset_y == 0 && s.width == config_.width && s.height == config_.height;
  if (whole && in16 == out16 && pixels.isContinuous()) {
    data = pixels.data;
  } else {
    std::uint8_t* out = m.image.data();
    for (std::uint32_t r = 0; r < s.height; ++r) {
      const int row = static_cast<int>(s.offset_y + r);
      if (in16 && out16) {
        std::memcpy(out + r * s.width * 2, pixels.ptr<std::uint16_t>(row) + s.offset_x, s.width * 2);
      } else if (in16) {
        const std::uint16_t* in = pixels.ptr<std::uint16_t>(row) + s.offset_x;
        for (std::uint32_t c = 0; c < s.width; ++c) out[r * s.width + c] = static_cast<std::uint8_t>(in[c] >> 8);
      } else if (out16) {
        const std::uint8_t* in = pixels.ptr<std::uint8_t>(row) + s.offset_x;
        std::uint16_t* o = reinterpret_cast<std::uint16_t*>(out + r * s.width * 2);
        for (std::uint32_t c = 0; c < s.width; ++c) o[c] = static_cast<std::uint16_t>(in[c] << 8);
      } else {
        std::memcpy(out + r * s.width, pixels.ptr<std::uint8_t>(row) + s.offset_x, s.width);
      }
    }
    data = out;
  }

  // One GVSP block: leader (packet 0), payloads (1..n), trailer (n + 1).
  block_id_ = block_id_ == 0xffff ? 1 : static_cast<std::uint16_t>(block_id_ + 1);
  const std::size_t per_packet = GvspDataPerPacket(s.packet_size);
  const std::size_t n_payload = (bytes + per_packet - 1) / per_packet;
  const std::size_t n = n_payload + 2;  // <= msgs.size(): sized for kMinPacketSize and 2-byte pixels
  m.destination.sin_addr.s_addr = htonl(s.destination_ip);
  m.destination.sin_port = htons(s.destination_port);
  std::uint8_t* h = m.headers.data();
  WriteGvspImageLeader(h, block_id_, static_cast<std::uint64_t>(header.timestamp_ns), s.pixel_format, s.width,
                       s.height, s.offset_x, s.offset_y);
  std::uint8_t* payload_headers = h + kGvspLeaderSize;
  std::uint8_t* trailer = payload_headers + n_payload * kGvspHeaderSize;
  WriteGvspImageTrailer(trailer, block_id_, static_cast<std::uint32_t>(n_payload + 1), s.height);
  for (std::size_t k = 0; k < n; ++k) {
    iovec* v = &m.iov[2 * k];
    msghdr& msg = m.msgs[k].msg_hdr;
    msg = msghdr{};
    msg.msg_name = &m.destination;
    msg.msg_namelen = sizeof m.destination;
    msg.msg_iov = v;
    if (k == 0) {
      v[0] = {h, kGvspLeaderSize};
      msg.msg_iovlen = 1;
    } else if (k == n - 1) {
      v[0] = {trailer, kGvspTrailerSize};
      msg.msg_iovlen = 1;
    } else {
      const std::size_t i = k - 1;
      std::uint8_t* ph = payload_headers + i * kGvspHeaderSize;
      WriteGvspPayloadHeader(ph, block_id_, static_cast<std::uint32_t>(k));
      const std::size_t off = i * per_packet;
      v[0] = {ph, kGvspHeaderSize};
      v[1] = {const_cast<std::uint8_t*>(data) + off, std::min(per_packet, bytes - off)};
      msg.msg_iovlen = 2;
    }
  }
  // Paced to the link: bursts of at most kPacedBatchBytes, each sent when the previous one has left.
  const bool paced = config_.link_mbps > 0.0;
  const double ns_per_byte = paced ? 8000.0 / config_.link_mbps : 0.0;
  const std::int64_t delay_ns = paced ? static_cast<std::int64_t>(m.Reg(kGvbsStreamChannel0PacketDelay)) : 0;
  if (paced) wire_free_ns_ = std::max(wire_free_ns_, MonotonicNs());
  std::size_t done = 0;
  while (done < n) {
    std::size_t batch = 0, batch_bytes = 0;
    while (done + batch < n && batch < kSendBatch && (batch == 0 || !paced || batch_bytes < kPacedBatchBytes)) {
      const msghdr& msg = m.msgs[done + batch].msg_hdr;
      std::size_t bytes_k = 28 + kEthernetOverhead;  // IP + UDP headers, Ethernet framing
      for (std::size_t v = 0; v < msg.msg_iovlen; ++v) bytes_k += msg.msg_iov[v].iov_len;
      batch_bytes += bytes_k;
      ++batch;
    }
    if (paced && wire_free_ns_ > MonotonicNs()) SleepUntil(wire_free_ns_);
    const int sent = ::sendmmsg(m.sock, &m.msgs[done], static_cast<unsigned>(batch), 0);
    if (sent < 0 && errno == EINTR) continue;
    if (sent <= 0) {
      ++stats_.send_errors;
      stats_.packets_sent += done;
      return GvSendResult::kSendFailed;
    }
    if (paced) {
      // What was sent (all of the batch, or its first `sent` packets) holds the link this long.
      const double share = static_cast<double>(sent) / static_cast<double>(batch);
      wire_free_ns_ += static_cast<std::int64_t>(share * batch_bytes * ns_per_byte) + sent * delay_ns;
    }
    done += static_cast<std::size_t>(sent);
  }
  stats_.packets_sent += n;
  ++stats_.frames_sent;
  return GvSendResult::kSent;
}

}  // namespace arcloop::twin_camera
