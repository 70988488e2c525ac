#pragma once
// GvTwinCamera: the twin's GigE Vision camera, the one the daemon's GenICam source reads when the cell
// YAML says `camera.source.kind: genicam` and the cell is the twin.
//
// Control (GVCP) is Aravis's fake GigE Vision camera (ArvGvFakeCamera, libaravis 0.8): discovery
// answers, the bootstrap and camera registers, the GenICam XML, the control privilege and its
// heartbeat, on <address>:3956 (UDP; the port is fixed by GigE Vision and by Aravis, client and
// camera side alike). The stream (GVSP) is this class: each frame the twin hands to Send() goes out
// once, as one GVSP block (leader, payload packets, trailer) to the stream destination the client
// programmed (SCDA/SCP), stamped with the frame's own time; the camera never makes a frame up nor
// repeats one. The fake camera's own streaming thread is kept silent: Aravis streams from it only in
// free-running or software-trigger mode, so its trigger registers hold "trigger on, source Line0"
// and the GenICam features a client writes (TriggerMode, TriggerSource, TriggerSoftware,
// AcquisitionFrameRate/-Period) are moved to scratch registers of the XML the camera serves (the
// client reads back what it wrote; the frames still come when the twin renders them).
//
// What the client sets and the camera honours: PixelFormat Mono16 (raw counts, the default) or
// Mono8 (the counts' high byte), a region (Width, Height, OffsetX, OffsetY inside the sensor),
// GevSCPSPacketSize. Binning other than 1 and other pixel formats are refused per frame (counted).
//
// Loopback only: the address must be 127.x.x.x; the fake camera's discovery socket on
// 255.255.255.255:3956 is replaced by a socket on 127.0.0.1 that never receives (so no broadcast from
// elsewhere is ever answered), and frames go only to 127.x.x.x destinations.
//
// Pacing: a real camera's packets leave at its link's rate (and GevSCPD apart, when the client sets a
// packet delay); on loopback a frame sent in one burst overflows a receiver's socket buffer (Aravis
// without a packet socket loses packets at 30 frames/s), so the packets are paced to `link_mbps`.
//
// Units: pixels; timestamps in ns of the twin's clock, sent as camera ticks at 1 GHz
// (GevTimestampTickFrequency = 1e9, so ticks = ns).
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "arcloop/camera/frame_message.h"

namespace arcloop::twin_camera {

struct GvTwinCameraConfig {
  std::string address = "127.0.0.1";  ///< IPv4 loopback address the camera answers on
  std::string serial = "TWIN01";      ///< serial number = DeviceID (1..15 characters)
  std::uint32_t width = 320;          ///< sensor width (px); frames must have this size
  std::uint32_t height = 240;         ///< sensor height (px)
  double fps = 30.0;                  ///< AcquisitionFrameRate the camera reports at start (Hz)
  std::uint32_t packet_size = 1400;   ///< initial GevSCPSPacketSize (bytes, IP + UDP headers included)
  /// The link the packets are paced to (Mbit/s; 1000: the A320's GigE), plus the client's GevSCPD
  /// between packets; 0: as fast as the socket takes them (loopback then outruns a receiver's socket
  /// buffer within one frame).
  double link_mbps = 1000.0;
};

/// What a client programmed (registers, read when asked).
struct GvStreamState {
  bool streaming = false;            ///< a controller holds the privilege, acquisition on, destination set
  std::uint32_t destination_ip = 0;  ///< SCDA, host byte order (0x7f000001 = 127.0.0.1)
  std::uint16_t destination_port = 0;
  std::uint32_t packet_size = 0;     ///< GevSCPSPacketSize (bytes)
  std::uint32_t width = 0, height = 0, offset_x = 0, offset_y = 0;  ///< region (px)
  std::uint32_t pixel_format = 0;    ///< PFNC
};

struct GvTwinCameraStats {
  std::uint64_t frames_received = 0;        ///< frames handed to Send (not repeated)
  std::uint64_t frames_sent = 0;            ///< sent as a GVSP block
  std::uint64_t frames_without_client = 0;  ///< no client streaming: nothing sent
  std::uint64_t frames_rejected = 0;        ///< wrong size/type, or a region/format/packet size not servable
  std::uint64_t frames_repeated = 0;        ///< frame index not above the last one: dropped, never sent twice
  std::uint64_t twin_index_gaps = 0;        ///< frame indices the twin skipped (its renderer's dropouts)
  std::uint64_t not_loopback = 0;           ///< frames not sent because the destination was not 127.x.x.x
  std::uint64_t send_errors = 0;            ///< frames whose packets the socket refused
  std::uint64_t packets_sent = 0;
};

enum class GvSendResult { kSent, kNoClient, kRepeated, kBadFrame, kNotServable, kNotLoopback, kSendFailed };

const char* ToString(GvSendResult result);

/// The version of the Aravis library the camera is built on ("0.8.26").
const char* AravisVersion();

class GvTwinCamera {
 public:
  GvTwinCamera(const GvTwinCamera&) = delete;
  GvTwinCamera& operator=(const GvTwinCamera&) = delete;
  GvTwinCamera(GvTwinCamera&&) = delete;
  GvTwinCamera& operator=(GvTwinCamera&&) = delete;

  /// Not real time: starts the fake camera on config.address:3956. Throws InvalidArgument for a bad
  /// config and std::runtime_error (naming the address) when the camera cannot start, e.g. another
  /// GigE Vision camera holds 3956 on that address.
  explicit GvTwinCamera(const GvTwinCameraConfig& config);
  ~GvTwinCamera();

  /// Frame path (no allocation, no lock, no throw, no logging; sleeps to pace the packets): sends
  /// `pixels` (CV_16UC1 or CV_8UC1, sensor size) with `header.timestamp_ns` as one GVSP block if a
  /// client is streaming. A frame whose
  /// `header.frame_index` is not above the last one is dropped (kRepeated); the first frame sets the
  /// index. Counts every outcome in stats().
  GvSendResult Send(const FrameHeader& header, const cv::Mat& pixels);

  /// What the client programmed now (reads the camera's registers).
  GvStreamState stream_state() const;
  const GvTwinCameraStats& stats() const { return stats_; }
  const GvTwinCameraConfig& config() const { return config_; }
  /// Sockets of the fake camera that were bound outside loopback and replaced (1: its discovery socket).
  int replaced_sockets() const { return replaced_sockets_; }
  /// The UDP port the GVSP packets come from (on config.address).
  std::uint16_t stream_source_port() const { return source_port_; }

 private:
  struct Impl;
  GvTwinCameraConfig config_;
  std::unique_ptr<Impl> impl_;
  GvTwinCameraStats stats_;
  int replaced_sockets_ = 0;
  std::uint16_t source_port_ = 0;
  bool have_index_ = false;
  std::uint64_t last_index_ = 0;
  std::uint16_t block_id_ = 0;
  std::int64_t wire_free_ns_ = 0;  ///< CLOCK_MONOTONIC time the paced link is free again
};

}  // namespace arcloop::twin_camera
