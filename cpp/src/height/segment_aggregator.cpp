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
  ARCLOOP_THROW_UNLESS(quality_excess > 0, "quality_excess: expected > 0 mm, got ", quality_excess);
  ARCLOOP_THROW_UNLESS(max_per_segment >= 1 && max_per_segment <= 1000000,
                       "max_per_segment: expected 1..1000000, got ", max_per_segment);
}

SegmentAggregator::SegmentAggregator(int n_segments, const SegmentAggregatorOptions& options)
    : n_segments_(n_segments), options_(options) {
  options_.Validate();
  ARCLOOP_THROW_UNLESS(n_segments >= 1 && n_segments <= 100000, "n_segments: expected 1..100000, got ",
                       n_segments);
  heights_.resize(static_cast<size_t>(n_segments) * options_.max_per_segment);
  qualities_.resize(heights_.size());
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
  if (!std::isfinite(height) || !std::isfinite(quality)) {
    ++poor_[segment];
    return true;
  }
  int& n = counts_[segment];
  if (n >= options_.max_per_segment) {
    ++overflow_;
    return false;
  }
  const size_t i = static_cast<size_t>(segment) * options_.max_per_segment + n;
  heights_[i] = height;
  qualities_[i] = quality;  // gated in Finish, against the whole layer's median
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

AggregateSummary SegmentAggregator::Summary() const {
  AggregateSummary r;
  std::vector<double> q;
  for (int s = 0; s < n_segments_; ++s) {
    const double* p = &qualities_[static_cast<size_t>(s) * options_.max_per_segment];
    q.insert(q.end(), p, p + counts_[s]);
    r.poor += poor_[s];
  }
  r.observations = static_cast<int>(q.size());
  r.quality_median_mm = q.empty() ? kNaN : Median(&q);
  // The chain's steady miss (a hand-eye calibration error) moves the gate up; never below max_quality.
  r.quality_gate_mm = q.empty() ? options_.max_quality
                                : std::max(options_.max_quality, r.quality_median_mm + options_.quality_excess);
  for (double x : q) r.poor += x > r.quality_gate_mm ? 1 : 0;
  return r;
}

std::vector<SegmentHeight> SegmentAggregator::Finish(AggregateSummary* summary) const {
  const AggregateSummary layer = Summary();
  if (summary != nullptr) *summary = layer;
  const double gate = layer.quality_gate_mm;
  std::vector<SegmentHeight> out(n_segments_);
  std::vector<double> accepted, deviations;
  for (int s = 0; s < n_segments_; ++s) {
    SegmentHeight& r = out[s];
    r.segment = s;
    r.total = totals_[s];
    r.poor = poor_[s];
    r.height = r.median = r.spread = kNaN;
    r.missing = true;
    const size_t first = static_cast<size_t>(s) * options_.max_per_segment;
    accepted.clear();
    for (int i = 0; i < counts_[s]; ++i) {
      if (qualities_[first + i] <= gate) {
        accepted.push_back(heights_[first + i]);
      } else {
        ++r.poor;  // step 1: the ray missed the axis by much more than the layer's steady miss
      }
    }
    const int n = static_cast<int>(accepted.size());
    if (n == 0) continue;
    // Median reorders the accepted heights; what follows does not depend on their order.
    const double median = Median(&accepted);
    const double* h = accepted.data();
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
