#pragma once
// GenicamSource: a GigE Vision camera (the cell's FLIR A320) read through Aravis 0.8's C API
// (Debian libaravis-dev), camera.source.kind "genicam". No Python on this path.
//
// Opening (camera.source.uri):
//   - an IPv4 address ("192.168.10.20"): the source talks to that address only. GVCP is unicast to
//     <uri>:3956 from the host address the kernel routes to it (found with connect() on a UDP
//     socket, which sends nothing); the stream comes back to that host address. No discovery,
//     nothing broadcast (arv_gv_device_new, not arv_open_device).
//   - anything else is an Aravis device id ("<vendor>-<serial>", the serial, the MAC, the
//     user-defined name): Aravis's GVCP discovery finds it, which BROADCASTS a discovery packet
//     (255.255.255.255:3956) on every IPv4 interface that is up. On a shared network use the address.
// Every (re)connect sets, in this order: PixelFormat (Mono16, or Mono8; read back), the ROI
// (OffsetX/Y, Width, Height; camera.source.roi [x, y, width, height] px, [] = the full sensor; read
// back), AcquisitionFrameRate (camera.source.fps, frames/s), the GVSP packet size
// (camera.source.packet_size bytes; 0 = negotiated by Aravis), then creates the stream with
// `n_buffers` buffers of PayloadSize bytes, allocated there and reused frame after frame, and
// starts a continuous acquisition. A camera that cannot stream the asked format (no Mono16 entry, a
// read-back that differs) is refused with an error naming the device and the formats it offers.
//
// Time. Frame::t_s = the frame's camera timestamp (the GVSP leader's, ns of the camera's clock)
// mapped to the host steady clock (SteadySeconds, s) by CameraClockMapper below: the offset
// host - camera is the running minimum of (host arrival - camera time) over the frames, allowed
// to rise by at most max_clock_drift (s/s) so it follows a camera clock slower than the host's.
// A camera timestamp of 0 (none) gives the arrival time. Frame::arrival_s is the queue's.
//
// Gaps. No frame for longer than camera.source.timeout_s (s), or Aravis's heartbeat reporting the
// control lost ("control-lost"), counts one gap: gaps() and errors() grow by one, the gap is logged
// with the device's name, the camera is released and re-opened every reconnect_delay_s until it
// answers again (logged, with the gap's length); frames() stays flat meanwhile, so a consumer
// sees the pause. The re-open is the same as the first open (same checks).
//
// Stream socket (packet_socket, camera.source.packet_socket): by default the stream arrives on a
// plain UDP socket bound to the host address, sized for all n_buffers frames (Aravis's own default
// is one frame, which loses packets when its thread is late). Aravis 0.8.26 can instead read a
// packet socket (AF_PACKET ring, when the process has CAP_NET_RAW): less transport CPU
// (docs/benchmarks.md), but its ring takes the interface's IPv4 traffic and the BPF filter is
// attached only after the ring is live (arvgvstream.c, _ring_buffer_loop: bind, then
// _set_socket_filter). On the busy shared loopback of the test machine its stream thread aborted
// the process twice in ~40 test runs, each time as a stream started (GLib "failed to allocate
// 34091302944 bytes": a frame sized from a packet id of 0x3F800000, likely another program's
// packet); never with the UDP socket. Use it only on an interface that carries the camera alone.
// A device that no longer answers is released on a separate thread (Aravis retries each GVCP
// write for ~2.5 s), so reconnecting starts at once; Stop() waits for those releases.
//
// Threads and real time: one acquisition thread per source pops Aravis's completed buffers,
// checks status, pixel format and size, maps the time, copies the pixels into the FrameQueue and
// gives the buffer back. That per-frame path allocates nothing (the frame is a cv::Mat header over
// Aravis's buffer; FrameQueue reuses its slots), takes no lock, never throws and never logs; bad
// frames are counted (the first wrong-format frame of a connection is logged after the frame is
// handed back). Connecting, gaps and reconnects run on the same thread outside that path.
// Aravis's own threads reassemble the packets (its stream thread) and keep control (heartbeat).
#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "arcloop/daemon/camera_source.h"
#include "arcloop/daemon/frame_queue.h"

namespace arcloop::daemon {

/// What a GenicamSource opens and how (the camera.source keys of the cell YAML).
struct GenicamSourceOptions {
  std::string uri;                   ///< camera IPv4 address or Aravis device id (camera.source.uri)
  std::string pixel_format{"Mono16"};///< "Mono16" (raw counts) or "Mono8" (camera.source.pixel_format)
  double fps{30.0};                  ///< AcquisitionFrameRate asked (frames/s; <= 0 keeps the camera's)
  std::vector<int> roi;              ///< [x, y, width, height] (px) or empty = the full sensor
  int packet_size{0};                ///< GVSP packet size (bytes); 0 = negotiated by Aravis
  double timeout_s{1.0};             ///< longest wait for a frame before a gap is counted (s)
  int n_buffers{8};                  ///< stream buffers allocated at each (re)connect (camera.source.n_buffers)
  double reconnect_delay_s{0.5};     ///< wait between two failed re-opens (s)
  int stream_nice{-10};              ///< nice level of Aravis's packet-receiving thread (-20..19; 0 = as
                                     ///< the process); needs CAP_SYS_NICE, else it stays (info()"stream_priority")
  double open_timeout_s{0.0};        ///< the first open retries this long before it fails (s; a camera
                                     ///< still booting, or the twin's starting beside the daemon)
  double max_clock_drift{2e-4};      ///< fastest rise of the clock offset followed (s/s, 2e-4 = 200 ppm)
  bool packet_socket{false};         ///< true: let Aravis receive on a packet socket (AF_PACKET, needs
                                     ///< CAP_NET_RAW; less CPU) - see "Stream socket" above; false: UDP

  /// From the resolved camera.source section (keys uri, pixel_format, fps, roi, packet_size,
  /// timeout_s, open_timeout_s, packet_socket). Throws InvalidArgument naming the camera.source key that is wrong.
  static GenicamSourceOptions FromConfig(const nlohmann::json& source);
  /// Throws InvalidArgument naming the first option out of range.
  void Validate() const;
};

/// Maps one camera's timestamps to the host steady clock (see the header comment). Real time:
/// Map() allocates nothing, never throws. Not thread-safe (one per acquisition thread).
///
/// Method: each frame gives a sample s = t_arrival - t_camera (s) = offset + latency, latency >= 0.
/// The estimate is o_k = min(s_k, o_{k-1} + max_drift * (t_arrival_k - t_arrival_{k-1})): a running
/// minimum (it drops at once to the fastest frame, so it tracks a camera clock running faster than
/// the host's) that may rise by max_drift s/s (so it follows one running slower). The mapped time
/// t_camera + o_k is then never later than the arrival, increases with the camera time, and exceeds
/// the true (offset + smallest latency) by at most max_drift x (time since the last
/// fastest-latency frame). Camera times are kept relative to the first one (int64 ns) so the
/// double arithmetic keeps ns resolution. A camera time that goes backwards, or a sample more
/// than 1 s above the estimate, means the camera clock was reset: the mapper starts again.
class CameraClockMapper {
 public:
  /// max_drift: the fastest rise of the offset followed (s/s).
  explicit CameraClockMapper(double max_drift = 2e-4);

  /// Forgets the clock (a new connection: the camera may have been power-cycled).
  void Reset();
  /// The frame's time on the host clock (s): camera timestamp t_camera_ns (ns, camera clock) of a
  /// frame that arrived at t_arrival_s (s, host steady clock).
  double Map(std::int64_t t_camera_ns, double t_arrival_s);
  /// The current offset (s): host time of the camera time at the first frame since Reset().
  double offset_s() const { return offset_s_; }
  /// Times the camera clock was seen to jump backwards (and the mapper restarted).
  long restarts() const { return restarts_; }

 private:
  double max_drift_;
  bool started_{false};
  std::int64_t t0_camera_ns_{0};  // camera time of the first frame since Reset (ns)
  std::int64_t last_camera_ns_{0};
  double last_arrival_s_{0.0};
  double offset_s_{0.0};
  long restarts_{0};
};

/// Counters of a GenicamSource; every field is monotonic over the source's life.
struct GenicamStats {
  long frames{0};          ///< frames pushed to the queue (or dropped by it)
  long errors{0};          ///< frames not delivered (incomplete, wrong format or size) + gaps
  long gaps{0};            ///< gaps counted (timeouts or control lost), each followed by reconnects
  long incomplete{0};      ///< buffers Aravis completed with a status other than success
  long wrong_format{0};    ///< frames of another pixel format than the one asked
  long bad_image{0};       ///< frames that are no image, or smaller than their width, height, format
  long missed{0};          ///< frames the camera's frame counter skipped while connected
  long reconnects{0};      ///< successful re-opens after a gap
  long failed_opens{0};    ///< re-open attempts that failed
  double gap_s{0.0};       ///< total time from the last frame before a gap to the re-open (s)
  double clock_offset_s{0.0};  ///< CameraClockMapper::offset_s of the current connection (s)
  double handover_s{0.0};  ///< total wall time of the per-frame path, buffer popped -> given back (s)
};

class GenicamSource : public CameraSource {
 public:
  GenicamSource(const GenicamSource&) = delete;
  GenicamSource& operator=(const GenicamSource&) = delete;
  /// Opens the camera (the first open, retried every reconnect_delay_s for open_timeout_s: the
  /// last failure throws std::runtime_error naming the device and what failed; a bad option throws
  /// InvalidArgument) and starts the acquisition thread,
  /// which pushes every frame into `queue`.
  GenicamSource(const GenicamSourceOptions& options, FrameQueue& queue);
  ~GenicamSource() override;

  /// Stops the acquisition thread and releases the camera. Idempotent.
  void Stop() override;
  long frames() const override;
  long errors() const override;
  long gaps() const override;
  GenicamStats stats() const;

  /// Not real time. "<vendor> <model> <serial> (<uri>)" of the camera opened, or the uri.
  std::string device() const;
  /// Not real time. What the camera streams: pixel format name, width, height (px), offset (px),
  /// frame rate (frames/s) and packet size (bytes) as read back at the last open.
  nlohmann::json info() const;
  /// Not real time. The last open or stream error ("" if none).
  std::string last_error() const;
  /// Whether a camera is connected (false during a gap).
  bool connected() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Opens a GenicamSource (see its constructor).
std::unique_ptr<GenicamSource> OpenGenicamSource(const GenicamSourceOptions& options, FrameQueue& queue);

/// Whether a GigE Vision device answers a GVCP register read (bootstrap register 0x0000, the
/// version) at `ipv4`:3956 within timeout_s (s). One unicast UDP datagram to that address only.
/// False for an address that does not parse. Not real time.
bool GvcpAnswers(const std::string& ipv4, double timeout_s);

}  // namespace arcloop::daemon
