#pragma once
// Frame letters and notation (heights in the part frame P): docs/frames.md.
// SegmentAggregator: per-segment layer heights from many flame observations.
//
// Each observation is tagged with the segment (the job line / MOVL of the layer that was running
// when the frame was taken) and carries a height (mm) and its quality (the ray-to-torch-axis
// distance, mm). The quality gate follows the layer's steady miss: with q50 the median quality of
// all the layer's observations (every segment), gate = max(max_quality, q50 + quality_excess). A
// calibration error makes every ray miss the axis by about the same distance, orthogonal to the
// plane (ray, axis), which does not bias the height; spatter and reflections miss by much more.
// Per segment the robust rule is:
//   1. drop observations whose quality exceeds the gate or whose height or quality is not finite;
//   2. median m and MAD of the rest; scale s = max(1.4826 * MAD, min_scale);
//   3. keep |h - m| <= reject_k * s (default 3 scaled MADs, ~3 sigma for Gaussian noise);
//   4. height = mean of the kept, spread = their sample standard deviation, count = how many.
// A segment with fewer than min_count kept observations is missing: height NaN and missing=true,
// never zero, so the controller can tell "no reading" from "no material".
//
// Real time: Add() allocates nothing (storage for max_per_segment observations per segment is
// made in the constructor), takes no lock (one thread owns an aggregator) and never throws;
// overflow and out-of-range segments are counted. Add() stores every finite observation with its
// quality (the gate needs the whole layer); only a non-finite height or quality is poor at once.
// Finish() and Summary() are not real time (they sort).
#include <cstdint>
#include <vector>

namespace arcloop {

struct SegmentAggregatorOptions {
  int min_count = 5;           ///< kept observations needed for a reading (>= 1)
  double reject_k = 3.0;       ///< rejection threshold in scaled MADs (> 0)
  double min_scale = 0.05;     ///< floor of the robust scale (mm, > 0): identical readings reject nothing
  double max_quality = 2.0;    ///< smallest quality gate: ray-to-axis distance always accepted (mm, > 0)
  double quality_excess = 1.0; ///< gate above the layer's median ray-to-axis distance (mm, > 0)
  int max_per_segment = 1024;  ///< storage per segment (finite observations, any quality, >= 1)

  /// Throws InvalidArgument naming the first option out of range.
  void Validate() const;
};

struct SegmentHeight {
  int segment = 0;
  double height = 0.0;  ///< robust mean (mm); NaN when missing
  double median = 0.0;  ///< median of the quality-accepted observations (mm); NaN when none
  double spread = 0.0;  ///< sample standard deviation of the kept (mm); NaN when missing
  int count = 0;        ///< kept observations
  int rejected = 0;     ///< rejected as outliers (step 3)
  int poor = 0;         ///< dropped for quality over the gate or non-finite height/quality (step 1)
  int total = 0;        ///< observations added (including overflow)
  bool missing = true;
};

/// The layer's quality gate (step 1), over every segment.
struct AggregateSummary {
  double quality_median_mm = 0.0;  ///< median ray-to-axis distance of the stored observations (mm); NaN when none
  double quality_gate_mm = 0.0;    ///< the gate: max(max_quality, quality_median_mm + quality_excess) (mm)
  int observations = 0;            ///< stored observations (finite height and quality) the median is over
  int poor = 0;                    ///< dropped in step 1, all segments (over the gate or non-finite)
};

class SegmentAggregator {
 public:
  SegmentAggregator(const SegmentAggregator&) = default;
  SegmentAggregator& operator=(const SegmentAggregator&) = default;

  /// Segments are 0 .. n_segments - 1. Throws InvalidArgument on bad sizes or options.
  explicit SegmentAggregator(int n_segments, const SegmentAggregatorOptions& options = {});

  /// Real time. Adds one observation: height (mm), quality = ray-to-axis distance (mm).
  /// Returns false (and counts it) when the segment is out of range or its storage is full.
  bool Add(int segment, double height, double quality = 0.0);

  /// Not real time. One entry per segment, in segment order; *summary (if not null) gets the gate.
  std::vector<SegmentHeight> Finish(AggregateSummary* summary = nullptr) const;

  /// Not real time. The layer's quality median and gate as Finish() computes them.
  AggregateSummary Summary() const;

  /// Forgets every observation (start of the next layer).
  void Reset();

  int n_segments() const { return n_segments_; }
  const SegmentAggregatorOptions& options() const { return options_; }
  std::uint64_t out_of_range() const { return out_of_range_; }
  std::uint64_t overflow() const { return overflow_; }

 private:
  int n_segments_;
  SegmentAggregatorOptions options_;
  std::vector<double> heights_;    // n_segments x max_per_segment
  std::vector<double> qualities_;  // same layout: ray-to-axis distance (mm) of each stored height
  std::vector<int> counts_;        // stored per segment
  std::vector<int> totals_;        // added per segment
  std::vector<int> poor_;          // non-finite height or quality (the rest of step 1 is in Finish)
  std::uint64_t out_of_range_ = 0;
  std::uint64_t overflow_ = 0;
};

}  // namespace arcloop
