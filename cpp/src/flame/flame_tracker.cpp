// FlameTracker: see arcloop/flame_tracker.h.
#include "arcloop/flame/flame_tracker.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

#include "arcloop/util/throw.h"

namespace arcloop {

FlameComponentRule ParseFlameComponentRule(const std::string& name) {
  if (name == "highest_mean") return FlameComponentRule::kHighestMean;
  if (name == "largest_area") return FlameComponentRule::kLargestArea;
  if (name == "brightest_peak") return FlameComponentRule::kBrightestPeak;
  if (name == "nearest_to_last") return FlameComponentRule::kNearestToLast;
  ARCLOOP_THROW_UNLESS(false, "rule: expected highest_mean, largest_area, brightest_peak or nearest_to_last, got '",
                       name, "'");
  return FlameComponentRule::kHighestMean;  // unreachable
}

std::string ToString(FlameComponentRule rule) {
  switch (rule) {
    case FlameComponentRule::kHighestMean: return "highest_mean";
    case FlameComponentRule::kLargestArea: return "largest_area";
    case FlameComponentRule::kBrightestPeak: return "brightest_peak";
    case FlameComponentRule::kNearestToLast: return "nearest_to_last";
  }
  return "?";
}

FlameCentroid ParseFlameCentroid(const std::string& name) {
  if (name == "binary") return FlameCentroid::kBinary;
  if (name == "intensity_weighted") return FlameCentroid::kIntensityWeighted;
  ARCLOOP_THROW_UNLESS(false, "centroid: expected binary or intensity_weighted, got '", name, "'");
  return FlameCentroid::kBinary;  // unreachable
}

std::string ToString(FlameCentroid centroid) {
  return centroid == FlameCentroid::kBinary ? "binary" : "intensity_weighted";
}

const char* ToString(FlameStatus status) {
  switch (status) {
    case FlameStatus::kDetected: return "detected";
    case FlameStatus::kNoHotPixels: return "no_hot_pixels";
    case FlameStatus::kNoComponent: return "no_component";
    case FlameStatus::kInvalidFrame: return "invalid_frame";
  }
  return "?";
}

void FlameTrackerOptions::Validate() const {
  ARCLOOP_THROW_UNLESS(std::isfinite(floor_16u) && floor_16u >= 0 && floor_16u < 65535,
                       "floor_16u: expected 0 <= floor_16u < 65535 raw counts, got ", floor_16u);
  ARCLOOP_THROW_UNLESS(std::isfinite(floor_8u) && floor_8u >= 0 && floor_8u < 255,
                       "floor_8u: expected 0 <= floor_8u < 255, got ", floor_8u);
  ARCLOOP_THROW_UNLESS(ratio > 0 && ratio < 1, "ratio: expected 0 < ratio < 1, got ", ratio);
  ARCLOOP_THROW_UNLESS(min_area >= 1, "min_area: expected >= 1 px, got ", min_area);
  ARCLOOP_THROW_UNLESS(max_area_fraction > 0 && max_area_fraction <= 1,
                       "max_area_fraction: expected 0 < max_area_fraction <= 1, got ", max_area_fraction);
  ARCLOOP_THROW_UNLESS(roi_min_peak_ratio >= 0 && roi_min_peak_ratio <= 1,
                       "roi_min_peak_ratio: expected 0..1, got ", roi_min_peak_ratio);
  ARCLOOP_THROW_UNLESS(roi_refresh_frames >= 0, "roi_refresh_frames: expected >= 0, got ", roi_refresh_frames);
  ARCLOOP_THROW_UNLESS(roi_margin >= 1, "roi_margin: expected >= 1 px, got ", roi_margin);
  ARCLOOP_THROW_UNLESS(max_width >= 1 && max_width <= 4096 && max_height >= 1 && max_height <= 4096,
                       "max_width/max_height: expected 1..4096 px, got ", max_width, "x", max_height);
}

FlameTracker::FlameTracker(const FlameTrackerOptions& options) : options_(options) {
  options_.Validate();
  mask_.create(options_.max_height, options_.max_width, CV_8UC1);
  labels_.create(options_.max_height, options_.max_width, CV_32SC1);
  components_.resize(kMaxComponents + 1);
  column_any_.resize(options_.max_width);
  row_max_.resize(options_.max_height);
}

void FlameTracker::Reset() {
  locked_ = false;
  frames_since_full_ = 0;
  have_last_ = false;
}

template <typename Pixel>
int FlameTracker::Accumulate(const cv::Mat& frame_rect, const cv::Mat& labels, int n_labels, int base, int ox,
                             int oy) {
  // Labels 1..n_labels-1 of this rectangle become components base+1 ..; beyond kMaxComponents
  // they are dropped (counted).
  const int n = std::min(n_labels - 1, kMaxComponents - base);
  if (n < n_labels - 1) stats_.labels_dropped += static_cast<std::uint64_t>(n_labels - 1 - std::max(n, 0));
  if (n <= 0) return 0;
  for (int l = 1; l <= n; ++l) {
    Component& c = components_[base + l];
    c.area = 0;
    c.x0 = std::numeric_limits<int>::max();
    c.y0 = std::numeric_limits<int>::max();
    c.x1 = -1;
    c.y1 = -1;
    c.sum_u = c.sum_v = c.sum_i = c.sum_iu = c.sum_iv = 0.0;
    c.peak = 0.0;
  }
  for (int y = 0; y < labels.rows; ++y) {
    const int* L = labels.ptr<int>(y);
    const Pixel* P = frame_rect.ptr<Pixel>(y);
    const int yy = y + oy;
    for (int x = 0; x < labels.cols; ++x) {
      const int l = L[x];
      if (l == 0 || l > n) continue;
      Component& c = components_[base + l];
      const double i = static_cast<double>(P[x]);
      const int xx = x + ox;
      ++c.area;
      c.x0 = std::min(c.x0, xx);
      c.x1 = std::max(c.x1, xx);
      c.y0 = std::min(c.y0, yy);
      c.y1 = std::max(c.y1, yy);
      c.sum_u += xx;
      c.sum_v += yy;
      c.sum_i += i;
      c.sum_iu += i * xx;
      c.sum_iv += i * yy;
      c.peak = std::max(c.peak, i);
    }
  }
  return n;
}

namespace {

// Per-row maxima of src into row_max (one vectorisable pass); returns the overall maximum.
template <typename Pixel>
int RowMax(const cv::Mat& src, int* row_max) {
  int overall = 0;
  for (int r = 0; r < src.rows; ++r) {
    const Pixel* p = src.ptr<Pixel>(r);
    Pixel m = 0;
    for (int x = 0; x < src.cols; ++x) m = std::max(m, p[x]);
    row_max[r] = m;
    overall = std::max(overall, static_cast<int>(m));
  }
  return overall;
}

// mask row = 255 where p > threshold; ORs it into the column projection `col`.
template <typename Pixel>
void MaskRow(const Pixel* p, int w, int threshold, std::uint8_t* mask, std::uint8_t* col) {
  const Pixel t = static_cast<Pixel>(threshold);
  for (int x = 0; x < w; ++x) {
    const std::uint8_t m = p[x] > t ? 0xFF : 0x00;
    mask[x] = m;
    col[x] |= m;
  }
}

}  // namespace

FlameStatus FlameTracker::Search(const cv::Mat& frame, const cv::Rect& region, FlameDetection* out) {
  const cv::Mat src = frame(region);
  const bool is16 = frame.depth() == CV_16U;
  const int w = region.width, h = region.height;
  int* row_max = row_max_.data();
  const double max_value = is16 ? RowMax<std::uint16_t>(src, row_max) : RowMax<std::uint8_t>(src, row_max);
  const double floor_value = is16 ? options_.floor_16u : options_.floor_8u;
  if (max_value <= floor_value) return FlameStatus::kNoHotPixels;
  const double threshold = std::max(floor_value, options_.ratio * max_value);
  // Integer pixels: p > threshold <=> p > floor(threshold).
  const double integer_threshold = std::floor(threshold);
  const int ithr = static_cast<int>(integer_threshold);

  // Label only where the hot pixels are: a component lies within one band of consecutive rows
  // that hold hot pixels (known from the row maxima), and within one run of columns of that
  // band's column projection. Each such rectangle is labelled on its own (cv::connectedComponents,
  // 4-connected), so the cost follows the hot area, not the frame: one pass over the frame for
  // the maxima, then work on the hot rows only.
  cv::Mat mask = mask_(cv::Rect(0, 0, w, h));
  int n_components = 0;
  for (int r = 0; r < h;) {
    if (row_max[r] <= ithr) {
      ++r;
      continue;
    }
    const int r0 = r;
    std::uint8_t* col = column_any_.data();
    std::fill(col, col + w, std::uint8_t{0});
    for (; r < h && row_max[r] > ithr; ++r) {
      if (is16) MaskRow(src.ptr<std::uint16_t>(r), w, ithr, mask.ptr<std::uint8_t>(r), col);
      else MaskRow(src.ptr<std::uint8_t>(r), w, ithr, mask.ptr<std::uint8_t>(r), col);
    }
    const int r1 = r;  // exclusive
    for (int c = 0; c < w;) {
      if (!col[c]) {
        ++c;
        continue;
      }
      const int c0 = c;
      while (c < w && col[c]) ++c;
      const cv::Rect rect(c0, r0, c - c0, r1 - r0);
      cv::Mat labels = labels_(cv::Rect(0, 0, rect.width, rect.height));
      const int n_labels = cv::connectedComponents(mask(rect), labels, 4, CV_32S);
      n_components += is16 ? Accumulate<std::uint16_t>(src(rect), labels, n_labels, n_components, c0, r0)
                           : Accumulate<std::uint8_t>(src(rect), labels, n_labels, n_components, c0, r0);
    }
  }
  if (n_components == 0) return FlameStatus::kNoHotPixels;

  const double max_area = options_.max_area_fraction * static_cast<double>(frame.rows) * frame.cols;
  const int ox = region.x;  // component (region coordinates) -> full-frame coordinates
  const int oy = region.y;
  int best = 0;
  int passed = 0;
  double best_score = -std::numeric_limits<double>::infinity();
  double best_tie = -std::numeric_limits<double>::infinity();
  for (int l = 1; l <= n_components; ++l) {
    const Component& c = components_[l];
    if (c.area < options_.min_area || c.area > max_area) continue;
    ++passed;
    const double mean = c.sum_i / c.area;
    double score = 0.0, tie = 0.0;
    switch (options_.rule) {
      case FlameComponentRule::kHighestMean: score = mean; tie = c.area; break;
      case FlameComponentRule::kLargestArea: score = c.area; tie = mean; break;
      case FlameComponentRule::kBrightestPeak: score = c.peak; tie = mean; break;
      case FlameComponentRule::kNearestToLast:
        if (have_last_) {
          const double du = ox + c.sum_u / c.area - last_.u;
          const double dv = oy + c.sum_v / c.area - last_.v;
          score = -(du * du + dv * dv);
          tie = mean;
        } else {
          score = mean;
          tie = c.area;
        }
        break;
    }
    if (score > best_score || (score == best_score && tie > best_tie)) {
      best = l;
      best_score = score;
      best_tie = tie;
    }
  }
  if (best == 0) return FlameStatus::kNoComponent;

  const Component& c = components_[best];
  double u = c.sum_u / c.area, v = c.sum_v / c.area;
  if (options_.centroid == FlameCentroid::kIntensityWeighted) {
    // Weights: intensity above the threshold, so pixels at the component's edge weigh ~0 and the
    // digitisation of the edge barely moves the centroid.
    const double w = c.sum_i - integer_threshold * c.area;
    if (w > 0) {
      u = (c.sum_iu - integer_threshold * c.sum_u) / w;
      v = (c.sum_iv - integer_threshold * c.sum_v) / w;
    }
  }
  out->u = ox + u;
  out->v = oy + v;
  out->area = c.area;
  out->mean_intensity = c.sum_i / c.area;
  out->peak_intensity = c.peak;
  out->bbox = PixelBox{ox + c.x0, oy + c.y0, c.x1 - c.x0 + 1, c.y1 - c.y0 + 1};
  out->threshold = threshold;
  out->from_roi = false;
  out->components = passed;
  return FlameStatus::kDetected;
}

FlameStatus FlameTracker::Detect(const cv::Mat& frame, FlameDetection* out) {
  ++stats_.frames;
  if (out == nullptr || frame.empty() || frame.dims != 2 || (frame.type() != CV_8UC1 && frame.type() != CV_16UC1) ||
      frame.cols > options_.max_width || frame.rows > options_.max_height) {
    ++stats_.invalid_frames;
    return FlameStatus::kInvalidFrame;
  }
  const cv::Rect full(0, 0, frame.cols, frame.rows);
  FlameDetection det;
  FlameStatus status = FlameStatus::kNoHotPixels;
  bool done = false;
  const bool refresh = options_.roi_refresh_frames > 0 && frames_since_full_ >= options_.roi_refresh_frames;
  if (options_.roi_tracking && locked_ && refresh) ++stats_.roi_refreshes;
  if (options_.roi_tracking && locked_ && !refresh) {
    const int m = options_.roi_margin;
    const cv::Rect roi = cv::Rect(last_.bbox.x - m, last_.bbox.y - m, last_.bbox.width + 2 * m,
                                  last_.bbox.height + 2 * m) & full;
    if (roi.area() > 0 && roi.area() < full.area()) {
      ++stats_.roi_searches;
      status = Search(frame, roi, &det);
      if (status == FlameStatus::kDetected) {
        // A component on the ROI's inner border may continue outside it: look at the whole frame.
        const bool touches = (det.bbox.x == roi.x && roi.x > 0) || (det.bbox.y == roi.y && roi.y > 0) ||
                             (det.bbox.x + det.bbox.width == roi.x + roi.width && roi.x + roi.width < full.width) ||
                             (det.bbox.y + det.bbox.height == roi.y + roi.height && roi.y + roi.height < full.height);
        const bool dim = det.peak_intensity < options_.roi_min_peak_ratio * last_.peak_intensity;
        done = !touches && !dim;
        det.from_roi = done;
      }
      if (!done) ++stats_.roi_fallbacks;
    }
  }
  if (done) {
    ++frames_since_full_;
  } else {
    status = Search(frame, full, &det);
    frames_since_full_ = 0;
  }

  if (status == FlameStatus::kDetected) {
    ++stats_.detections;
    locked_ = true;
    have_last_ = true;
    last_ = det;
    *out = det;
  } else {
    locked_ = false;  // keep last_ for kNearestToLast
    if (status == FlameStatus::kNoHotPixels) ++stats_.no_hot_pixels;
    else ++stats_.no_component;
  }
  return status;
}

}  // namespace arcloop
