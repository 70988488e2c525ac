#pragma once
// Camera sources of the daemon: where IR frames come from. Each runs its own thread and
// pushes frames into a FrameQueue (which counts what it has to drop).
//   folder:       a folder of 16-bit (or 8-bit) PNG/TIFF frames, in name order, at a fixed rate
//   videocapture: an OpenCV VideoCapture device index, file, or GStreamer pipeline string
//   zenoh:        frames published by the twin (or a camera bridge) on arcloop/<cell>/camera/frame
//   genicam:      a GigE Vision camera through Aravis (genicam_source.h)
#include <atomic>
#include <memory>
#include <string>
#include <thread>

#include "arcloop/daemon/frame_queue.h"

namespace arcloop::daemon {

class CameraSource {
 public:
  CameraSource() = default;
  CameraSource(const CameraSource&) = delete;
  CameraSource& operator=(const CameraSource&) = delete;
  virtual ~CameraSource() = default;
  virtual void Stop() = 0;
  /// Frames produced so far (pushed or dropped).
  virtual long frames() const = 0;
  /// Frames the source could not read or decode.
  virtual long errors() const = 0;
  /// Times the source lost its camera and reconnected (GenICam); 0 for sources that do not.
  virtual long gaps() const { return 0; }
};

/// Plays the frames of `folder` (*.png, *.tif, *.tiff, sorted by name) at `fps`, stamped with
/// the steady clock; `loop` restarts at the end. Throws std::runtime_error naming the folder if it
/// holds no frame.
std::unique_ptr<CameraSource> OpenFolderSource(const std::string& folder, double fps, bool loop, FrameQueue& queue);

/// Reads an OpenCV VideoCapture: `device` is an index ("0"), a file, or a GStreamer pipeline
/// (a string containing '!'), frames stamped with the steady clock at arrival. Throws
/// std::runtime_error naming the device when it cannot be opened.
std::unique_ptr<CameraSource> OpenVideoCaptureSource(const std::string& device, FrameQueue& queue);

}  // namespace arcloop::daemon
