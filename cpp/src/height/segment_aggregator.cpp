// SegmentAggregator: see arcloop/segment_aggregator.h.
#include "arcloop/height/segment_aggregator.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "arcloop/util/median.h"
#include "arcloop/util/throw.h"

namespace arcloop {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}  // namespace

void SegmentAggregatorOptions::Validate() const {
  ARCLOOP_THROW_UNLESS(min_count >= 1, "min_count: expected >= 1, got ", min_count);
  ARCLOOP_THROW_UNLESS(reject_k > 0, "reject_k: expected > 0, got ", reject_k);
  ARCLOOP_THROW_UNLESS(min_scale > 0, "min_scale: expected > 0 mm, got ", min_scale);
  ARCLOOP_THROW_UNLESS(max_quality > 0, "max_quality: expected > 0 mm, got ", max_quality);
  ARCLOOP_THROW_UNLESS(max_per_segment >= 1 && max_per_segment <= 1000000,
                       "max_per_segment: expected 1..1000000, got ", max_per_segment);
}

SegmentAggregator::SegmentAggregator(int n_segments, const SegmentAggregatorOptions& options)
    : n_segments_(n_segments), options_(options) {
  options_.Validate();
  ARCLOOP_THROW_UNLESS(n_segments >= 1 && n_segments <= 100000, "n_segments: expected 1..100000, got ",
                       n_segments);
  heights_.resize(static_cast<size_t>(n_segments) * options_.max_per_segment);
  counts_.assign(n_segments, 0);
  totals_.assign(n_segments, 0);
  poor_.assign(n_segments, 0);
}

bool SegmentAggregator::Add(int segment, double height, double quality) {
  if (segment < 0 || segment >= n_segments_) {
    ++out_of_range_;
    return false;
  }
  ++totals_[segment];
  if (!std::isfinite(height) || !(quality <= options_.max_quality)) {
    ++poor_[segment];
    return true;
  }
  int& n = counts_[segment];
  if (n >= options_.max_per_segment) {
    ++overflow_;
    return false;
  }
  heights_[static_cast<size_t>(segment) * options_.max_per_segment + n] = height;
  ++n;
  return true;
}

void SegmentAggregator::Reset() {
  std::fill(counts_.begin(), counts_.end(), 0);
  std::fill(totals_.begin(), totals_.end(), 0);
  std::fill(poor_.begin(), poor_.end(), 0);
  out_of_range_ = 0;
  overflow_ = 0;
}

std::vector<SegmentHeight> SegmentAggregator::Finish() const {
  std::vector<SegmentHeight> out(n_segments_);
  std::vector<double> values, deviations;
  for (int s = 0; s < n_segments_; ++s) {
    SegmentHeight& r = out[s];
    r.segment = s;
    r.total = totals_[s];
    r.poor = poor_[s];
    r.height = r.median = r.spread = kNaN;
    r.missing = true;
    const int n = counts_[s];
    if (n == 0) continue;
    const double* h = &heights_[static_cast<size_t>(s) * options_.max_per_segment];
    values.assign(h, h + n);
    const double median = Median(&values);
    deviations.resize(n);
    for (int i = 0; i < n; ++i) deviations[i] = std::abs(h[i] - median);
    const double mad = Median(&deviations);
    const double limit = options_.reject_k * std::max(kMadToSigma * mad, options_.min_scale);
    double sum = 0.0;
    int kept = 0;
    for (int i = 0; i < n; ++i) {
      if (std::abs(h[i] - median) <= limit) {
        sum += h[i];
        ++kept;
      }
    }
    r.median = median;
    r.count = kept;
    r.rejected = n - kept;
    if (kept < options_.min_count) continue;
    const double mean = sum / kept;
    double ss = 0.0;
    for (int i = 0; i < n; ++i)
      if (std::abs(h[i] - median) <= limit) ss += (h[i] - mean) * (h[i] - mean);
    r.height = mean;
    r.spread = kept > 1 ? std::sqrt(ss / (kept - 1)) : 0.0;
    r.missing = false;
  }
  return out;
}

}  // namespace arcloop
