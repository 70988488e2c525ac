// FlameTracker per-frame time, full-frame and ROI mode, on frames written by
// bench/flame_tracker_bench.py (16-bit PNG sequences). Prints one JSON object per sequence;
// the Python script runs the lab's NumPy + OpenCV-Python method on the same frames and prints
// both side by side.
//   flame_tracker_bench <dir> <prefix> <n_frames> <repeats>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "arcloop/flame/flame_tracker.h"

using Clock = std::chrono::steady_clock;

namespace {

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

// Runs the sequence `repeats` times; returns the median per-frame time (us) and the detections
// of the last pass.
double Time(const std::vector<cv::Mat>& frames, bool roi, int repeats, int* detected, int* from_roi) {
  arcloop::FlameTrackerOptions o;
  o.roi_tracking = roi;
  arcloop::FlameTracker tracker(o);
  std::vector<double> us;
  us.reserve(frames.size() * repeats);
  arcloop::FlameDetection d;
  for (int r = 0; r < repeats; ++r) {
    tracker.Reset();
    *detected = 0;
    *from_roi = 0;
    for (const cv::Mat& f : frames) {
      const auto t0 = Clock::now();
      const auto status = tracker.Detect(f, &d);
      const auto t1 = Clock::now();
      us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
      if (status == arcloop::FlameStatus::kDetected) {
        ++*detected;
        *from_roi += d.from_roi;
      }
    }
  }
  return Median(us);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 5) {
    std::fprintf(stderr, "usage: %s <dir> <prefix> <n_frames> <repeats>\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1], prefix = argv[2];
  const int n = std::stoi(argv[3]), repeats = std::stoi(argv[4]);
  std::vector<cv::Mat> frames;
  for (int i = 0; i < n; ++i) {
    char name[64];
    std::snprintf(name, sizeof name, "%s_%03d.png", prefix.c_str(), i);
    cv::Mat f = cv::imread(dir + "/" + name, cv::IMREAD_UNCHANGED);
    if (f.empty()) {
      std::fprintf(stderr, "cannot read %s/%s\n", dir.c_str(), name);
      return 1;
    }
    frames.push_back(f);
  }
  int det_full = 0, det_roi = 0, roi_full = 0, roi_roi = 0;
  const double full_us = Time(frames, false, repeats, &det_full, &roi_full);
  const double roi_us = Time(frames, true, repeats, &det_roi, &roi_roi);
  std::printf(
      "{\"prefix\": \"%s\", \"width\": %d, \"height\": %d, \"frames\": %d, \"full_us\": %.3f, \"roi_us\": %.3f, "
      "\"detected_full\": %d, \"detected_roi\": %d, \"from_roi\": %d}\n",
      prefix.c_str(), frames[0].cols, frames[0].rows, n, full_us, roi_us, det_full, det_roi, roi_roi);
  return 0;
}
