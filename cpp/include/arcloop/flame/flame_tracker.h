#pragma once
// FlameTracker: finds the welding arc ("flame") in one IR frame and returns its pixel
// centroid. The lab's method (docs/process.md, camera) is the default: threshold at
// max(floor, ratio * max(frame)), 4-connected components, keep components with area > 4 px,
// choose the one with the highest mean intensity, take its centroid.
//
// Pixel coordinates: u to the right (column), v down (row), in pixels, OpenCV's convention that
// the centre of pixel (row r, column c) is at (u, v) = (c, r) — the same convention as
// cv::projectPoints / CameraModel, so a tracked centroid can go straight into PixelToRay.
// Intensities are in the frame's own unit: raw counts for 16-bit frames, grey levels for 8-bit.
//
// Real time: Detect() never throws, never takes a lock, does no I/O and allocates nothing of
// its own (mask, label and per-component buffers are sized once for max_width x max_height in
// the constructor). OpenCV's labelling (cv::connectedComponents) keeps a small internal
// equivalence table it allocates per call; it runs only on the small rectangles that hold the
// hot pixels (bands of hot rows split by empty columns), so its cost follows the hot area.
// Per-component statistics (area, box, sums for the centroids and the mean, peak) come from one
// pass of our own over the labels, instead of cv::connectedComponentsWithStats, whose stats and
// centroid matrices would be reallocated whenever the number of components changes.
//
// Once locked, the tracker searches a region of interest around the last detection (its box
// grown by roi_margin px) and falls back to the full frame when the ROI yields nothing or the
// chosen component touches the ROI's inner border (it may continue outside) or is much dimmer
// than the last detection (roi_min_peak_ratio). The ROI threshold is relative to the ROI's max.
#include <Eigen/Core>
#include <opencv2/core.hpp>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace arcloop {

/// Which of the components that pass the area gates is the flame.
enum class FlameComponentRule {
  kHighestMean,    ///< highest mean intensity (the lab's rule; ties -> larger area)
  kLargestArea,    ///< most pixels (ties -> higher mean)
  kBrightestPeak,  ///< highest single pixel (ties -> higher mean)
  kNearestToLast,  ///< centroid nearest the last detection; highest mean while there is none
};

/// How the reported centroid is computed from the chosen component's pixels.
enum class FlameCentroid {
  kBinary,             ///< mean of the pixel coordinates (the lab's centroid)
  kIntensityWeighted,  ///< coordinates weighted by intensity above the threshold (sub-pixel, less
                       ///< digitisation error at the component's edge; biased by saturation)
};

/// Parses "highest_mean" | "largest_area" | "brightest_peak" | "nearest_to_last"; throws
/// InvalidArgument otherwise.
FlameComponentRule ParseFlameComponentRule(const std::string& name);
std::string ToString(FlameComponentRule rule);
/// Parses "binary" | "intensity_weighted"; throws InvalidArgument otherwise.
FlameCentroid ParseFlameCentroid(const std::string& name);
std::string ToString(FlameCentroid centroid);

struct FlameTrackerOptions {
  /// Threshold floor for 16-bit frames (raw counts). Lab: 10000.
  double floor_16u = 10000.0;
  /// Threshold floor for 8-bit frames (grey levels). 8-bit IR frames are display-scaled (min-max or
  /// AGC), so the arc sits at or near 255; a floor at mid-scale rejects frames with no bright
  /// region while leaving the lab's 0.8 * max threshold (204 on a min-max frame) in charge.
  double floor_8u = 128.0;
  /// Threshold = max(floor, ratio * max over the searched region). Lab: 0.8. In (0, 1).
  double ratio = 0.8;
  /// Smallest component kept (px). Lab: area > 4, i.e. 5.
  int min_area = 5;
  /// Largest component kept, as a fraction of the full frame's area (rejects an all-max frame
  /// or a saturated camera). In (0, 1].
  double max_area_fraction = 0.1;
  FlameComponentRule rule = FlameComponentRule::kHighestMean;
  FlameCentroid centroid = FlameCentroid::kBinary;
  /// Search near the last detection once locked.
  bool roi_tracking = true;
  /// ROI = last detection's box grown by this many pixels on each side (px, >= 1).
  int roi_margin = 24;
  /// The ROI result stands only if the ROI's brightest pixel is at least this fraction of the last
  /// detection's peak; otherwise the arc may have left the ROI (a dimmer reflection stayed) and the
  /// full frame is searched. In [0, 1]; 0 disables the check.
  double roi_min_peak_ratio = 0.8;
  /// While locked, every this many ROI frames one frame searches the full frame again, so a lock
  /// that landed on the wrong hot spot (e.g. the bead after an arc jump) lasts at most this long.
  /// 0 = never.
  int roi_refresh_frames = 30;
  /// Largest frame accepted (px); buffers are sized for it. The A320 is 320x240.
  int max_width = 640;
  int max_height = 512;

  /// Throws InvalidArgument naming the first option out of range.
  void Validate() const;
};

/// Axis-aligned pixel box: columns [x, x + width), rows [y, y + height).
struct PixelBox {
  int x = 0;
  int y = 0;
  int width = 0;
  int height = 0;
};

struct FlameDetection {
  double u = 0.0;               ///< centroid column (px, pixel-centre convention)
  double v = 0.0;               ///< centroid row (px)
  int area = 0;                 ///< component size (px)
  double mean_intensity = 0.0;  ///< mean over the component (frame units)
  double peak_intensity = 0.0;  ///< brightest pixel of the component (frame units)
  PixelBox bbox;                ///< component box in full-frame pixels
  double threshold = 0.0;       ///< threshold used: pixels > threshold are hot (frame units)
  bool from_roi = false;        ///< found by the ROI search (not the full frame)
  int components = 0;           ///< components that passed the area gates
  Eigen::Vector2d uv() const { return {u, v}; }
};

enum class FlameStatus {
  kDetected,       ///< *out holds the flame
  kNoHotPixels,    ///< nothing above the floor: the arc is off (or the camera sees no arc)
  kNoComponent,    ///< hot pixels, but no component passed the area gates (spatter, all-max)
  kInvalidFrame,   ///< not CV_8UC1 / CV_16UC1, empty, or larger than max_width x max_height
};
const char* ToString(FlameStatus status);

/// Counters since construction or ResetStats(); read from the frame thread.
struct FlameTrackerStats {
  std::uint64_t frames = 0;
  std::uint64_t detections = 0;
  std::uint64_t roi_searches = 0;     ///< frames that tried the ROI first
  std::uint64_t roi_fallbacks = 0;    ///< of those, frames that needed the full frame
  std::uint64_t roi_refreshes = 0;    ///< full-frame searches forced by roi_refresh_frames
  std::uint64_t no_hot_pixels = 0;
  std::uint64_t no_component = 0;
  std::uint64_t invalid_frames = 0;
  std::uint64_t labels_dropped = 0;   ///< components beyond the per-frame capacity (ignored)
};

class FlameTracker {
 public:
  /// Not copyable (owns buffers); movable.
  FlameTracker(const FlameTracker&) = delete;
  FlameTracker& operator=(const FlameTracker&) = delete;
  FlameTracker(FlameTracker&&) = default;
  FlameTracker& operator=(FlameTracker&&) = default;

  /// Validates options (throws InvalidArgument) and allocates every buffer.
  explicit FlameTracker(const FlameTrackerOptions& options = {});

  /// Real time. Finds the flame in a CV_16UC1 or CV_8UC1 frame (any stride, any size up to
  /// max_width x max_height). On kDetected fills *out; otherwise *out is untouched.
  FlameStatus Detect(const cv::Mat& frame, FlameDetection* out);

  /// Drops the ROI lock and the last detection (e.g. at the start of a layer).
  void Reset();
  bool locked() const { return locked_; }
  const FlameTrackerOptions& options() const { return options_; }
  const FlameTrackerStats& stats() const { return stats_; }
  void ResetStats() { stats_ = {}; }

  /// Components tracked per search; more are counted in stats().labels_dropped and ignored.
  static constexpr int kMaxComponents = 1024;

 private:
  struct Component {
    int area;
    int x0, y0, x1, y1;  // inclusive box, searched-region coordinates
    double sum_u, sum_v, sum_i, sum_iu, sum_iv;
    double peak;
  };

  // Searches `region` of `frame`; fills *out with full-frame coordinates.
  FlameStatus Search(const cv::Mat& frame, const cv::Rect& region, FlameDetection* out);
  // Adds the labels of one rectangle (origin ox, oy in the searched region) as components
  // base+1 ...; returns how many were added.
  template <typename Pixel>
  int Accumulate(const cv::Mat& frame_rect, const cv::Mat& labels, int n_labels, int base, int ox, int oy);

  FlameTrackerOptions options_;
  cv::Mat mask_;    // CV_8U, max_height x max_width
  cv::Mat labels_;  // CV_32S, max_height x max_width
  std::vector<Component> components_;  // kMaxComponents + 1 (label 0 unused)
  std::vector<std::uint8_t> column_any_;  // max_width: column projection of a band of hot rows
  std::vector<int> row_max_;              // max_height: per-row maxima of the searched region
  FlameTrackerStats stats_;
  bool locked_ = false;
  bool have_last_ = false;
  int frames_since_full_ = 0;
  FlameDetection last_;
};

}  // namespace arcloop
