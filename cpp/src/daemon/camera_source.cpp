#include "arcloop/daemon/camera_source.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <stdexcept>
#include <vector>

#include "arcloop/daemon/steady_clock.h"

namespace arcloop::daemon {
namespace {

class FolderSource : public CameraSource {
 public:
  FolderSource(std::vector<std::string> files, double fps, bool loop, FrameQueue& queue)
      : files_(std::move(files)), period_(1.0 / fps), loop_(loop), queue_(queue) {
    thread_ = std::thread([this] { Run(); });
  }
  ~FolderSource() override { Stop(); }
  void Stop() override {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  long frames() const override { return frames_.load(); }
  long errors() const override { return errors_.load(); }

 private:
  void Run() {
    auto next = std::chrono::steady_clock::now();
    std::int64_t index = 0;
    do {
      for (const auto& f : files_) {
        if (stop_) return;
        cv::Mat img = cv::imread(f, cv::IMREAD_ANYDEPTH | cv::IMREAD_GRAYSCALE);
        if (img.empty()) {
          ++errors_;
          continue;
        }
        std::this_thread::sleep_until(next);
        next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(period_));
        queue_.Push(img, SteadySeconds(), index++);
        ++frames_;
      }
    } while (loop_ && !stop_);
  }
  std::vector<std::string> files_;
  double period_;
  bool loop_;
  FrameQueue& queue_;
  std::atomic<bool> stop_{false};
  std::atomic<long> frames_{0};
  std::atomic<long> errors_{0};
  std::thread thread_;
};

class VideoCaptureSource : public CameraSource {
 public:
  VideoCaptureSource(const std::string& device, FrameQueue& queue) : queue_(queue) {
    const bool is_index = !device.empty() && std::all_of(device.begin(), device.end(), ::isdigit);
    if (is_index) cap_.open(std::stoi(device));
    else if (device.find('!') != std::string::npos) cap_.open(device, cv::CAP_GSTREAMER);
    else cap_.open(device);
    if (!cap_.isOpened()) throw std::runtime_error("camera: cannot open VideoCapture '" + device + "'");
    // Raw 16-bit counts where the backend can deliver them (FLIR over GStreamer/V4L2).
    cap_.set(cv::CAP_PROP_CONVERT_RGB, 0);
    thread_ = std::thread([this] { Run(); });
  }
  ~VideoCaptureSource() override { Stop(); }
  void Stop() override {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    cap_.release();
  }
  long frames() const override { return frames_.load(); }
  long errors() const override { return errors_.load(); }

 private:
  void Run() {
    cv::Mat img, gray;
    std::int64_t index = 0;
    while (!stop_) {
      if (!cap_.read(img) || img.empty()) {
        ++errors_;
        if (errors_ > 100 && frames_ == 0) return;  // nothing will come
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
        continue;
      }
      const double t = SteadySeconds();
      if (img.channels() > 1) {
        cv::cvtColor(img, gray, cv::COLOR_BGR2GRAY);
        queue_.Push(gray, t, index++);
      } else {
        queue_.Push(img, t, index++);
      }
      ++frames_;
    }
  }
  cv::VideoCapture cap_;
  FrameQueue& queue_;
  std::atomic<bool> stop_{false};
  std::atomic<long> frames_{0};
  std::atomic<long> errors_{0};
  std::thread thread_;
};

}  // namespace

std::unique_ptr<CameraSource> OpenFolderSource(const std::string& folder, double fps, bool loop, FrameQueue& queue) {
  namespace fs = std::filesystem;
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(folder, ec)) {
    const auto ext = e.path().extension().string();
    if (ext == ".png" || ext == ".tif" || ext == ".tiff" || ext == ".PNG" || ext == ".TIF" || ext == ".TIFF")
      files.push_back(e.path().string());
  }
  if (ec) throw std::runtime_error("camera: cannot read folder '" + folder + "': " + ec.message());
  if (files.empty()) throw std::runtime_error("camera: folder '" + folder + "' holds no .png/.tif frames");
  if (!(fps > 0)) throw std::runtime_error("camera: fps must be > 0");
  std::sort(files.begin(), files.end());
  return std::make_unique<FolderSource>(std::move(files), fps, loop, queue);
}

std::unique_ptr<CameraSource> OpenVideoCaptureSource(const std::string& device, FrameQueue& queue) {
  return std::make_unique<VideoCaptureSource>(device, queue);
}

}  // namespace arcloop::daemon
