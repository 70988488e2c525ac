// SegmentAggregator on real flame tracks (fixtures/flame_tracks, RPI hot streaming run).
#include "arcloop/height/segment_aggregator.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

struct Track {
  int layer, job_line;
  double x, y, z;
};

std::vector<Track> ReadTracks() {
  std::ifstream in(std::string(ARCLOOP_TEST_DATA_DIR) + "/flame_tracks/hot_streaming_layers_0_1_50.csv");
  std::vector<Track> rows;
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    Track t;
    char c;
    std::stringstream ss(line);
    ss >> t.layer >> c >> t.job_line >> c >> t.x >> c >> t.y >> c >> t.z;
    rows.push_back(t);
  }
  return rows;
}

constexpr int kSegments = 49;  // job lines 0..48 of the streaming run

std::vector<SegmentHeight> AggregateLayer(const std::vector<Track>& rows, int layer,
                                          const SegmentAggregatorOptions& o = {}) {
  SegmentAggregator agg(kSegments, o);
  for (const auto& t : rows) {
    if (t.layer == layer) {
      EXPECT_TRUE(agg.Add(t.job_line, t.z));
    }
  }
  return agg.Finish();
}

TEST(SegmentAggregator, RealLayerCountsAndMissingSegments) {
  const auto rows = ReadTracks();
  ASSERT_EQ(rows.size(), 3481u);
  for (int layer : {0, 1, 50}) {
    std::map<int, int> n;  // independent count per job line
    for (const auto& t : rows)
      if (t.layer == layer) ++n[t.job_line];
    const auto seg = AggregateLayer(rows, layer);
    ASSERT_EQ(seg.size(), size_t(kSegments));
    for (const auto& s : seg) {
      const int expected = n.count(s.segment) ? n[s.segment] : 0;
      EXPECT_EQ(s.total, expected) << layer << ":" << s.segment;
      EXPECT_EQ(s.count + s.rejected, expected);
      if (expected == 0) {
        EXPECT_TRUE(s.missing);
        EXPECT_TRUE(std::isnan(s.height));  // missing is NaN, never zero
        EXPECT_EQ(s.count, 0);
      }
      if (!s.missing) {
        EXPECT_GE(s.count, 5);
        EXPECT_TRUE(std::isfinite(s.height));
        EXPECT_GE(s.spread, 0);
      }
    }
  }
  // Layer 0 of the real run has no reading on job lines 0, 29, 30 and 31.
  const auto base = AggregateLayer(rows, 0);
  std::vector<int> missing;
  for (const auto& s : base)
    if (s.missing) missing.push_back(s.segment);
  EXPECT_EQ(missing, (std::vector<int>{0, 29, 30, 31}));
}

TEST(SegmentAggregator, TooFewObservationsIsMissingNotZero) {
  const auto rows = ReadTracks();
  SegmentAggregatorOptions o;
  o.min_count = 10;  // layer 0, job line 1 has 9 readings
  const auto seg = AggregateLayer(rows, 0, o);
  EXPECT_TRUE(seg[1].missing);
  EXPECT_TRUE(std::isnan(seg[1].height));
  EXPECT_EQ(seg[1].total, 9);
  EXPECT_FALSE(std::isnan(seg[1].median));  // the readings are still summarised
}

TEST(SegmentAggregator, RejectsInjectedOutliersOnARealSegment) {
  const auto rows = ReadTracks();
  std::vector<double> z;
  for (const auto& t : rows)
    if (t.layer == 50 && t.job_line == 10) z.push_back(t.z);
  ASSERT_GT(z.size(), 20u);
  SegmentAggregator clean(1), dirty(1);
  double plain_sum = 0;
  for (double h : z) {
    clean.Add(0, h);
    dirty.Add(0, h);
    plain_sum += h;
  }
  // Spatter and a reflection: readings 15 mm high and 20 mm low.
  for (int i = 0; i < 5; ++i) {
    dirty.Add(0, z[i] + 15.0);
    dirty.Add(0, z[i] - 20.0);
    plain_sum += 2 * z[i] - 5.0;
  }
  const SegmentHeight a = clean.Finish()[0], b = dirty.Finish()[0];
  ASSERT_FALSE(a.missing);
  ASSERT_FALSE(b.missing);
  EXPECT_GE(b.rejected, 10);
  EXPECT_NEAR(b.height, a.height, 0.1);
  const double plain_mean = plain_sum / (z.size() + 10);
  EXPECT_GT(std::abs(plain_mean - a.height), 10 * std::abs(b.height - a.height) + 0.5);
}

TEST(SegmentAggregator, RobustMeanOfGaussianNoiseWithOutliers) {
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.3);
  SegmentAggregator agg(3);
  for (int i = 0; i < 400; ++i) agg.Add(1, 12.5 + noise(rng));
  for (int i = 0; i < 40; ++i) agg.Add(1, 30.0 + i);  // 9 % gross outliers
  for (int i = 0; i < 4; ++i) agg.Add(2, 7.0);          // too few
  const auto seg = agg.Finish();
  EXPECT_TRUE(seg[0].missing);
  EXPECT_EQ(seg[0].total, 0);
  EXPECT_NEAR(seg[1].height, 12.5, 0.05);
  EXPECT_NEAR(seg[1].spread, 0.3, 0.05);
  EXPECT_GE(seg[1].rejected, 40);
  EXPECT_LE(seg[1].rejected, 44);  // 3 scaled MADs drop ~0.3 % of the Gaussian ones
  EXPECT_TRUE(seg[2].missing);
  EXPECT_EQ(seg[2].count, 4);
  EXPECT_DOUBLE_EQ(seg[2].median, 7.0);
}

TEST(SegmentAggregator, QualityGateOverflowAndRange) {
  SegmentAggregatorOptions o;
  o.max_per_segment = 8;
  o.max_quality = 1.0;
  SegmentAggregator agg(2, o);
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(agg.Add(0, 3.0 + 0.01 * i, 0.5));
  EXPECT_TRUE(agg.Add(0, 100.0, 5.0));  // ray missed the torch axis by 5 mm: stored, poor at Finish
  EXPECT_TRUE(agg.Add(0, NAN));         // poor at once, not stored
  EXPECT_TRUE(agg.Add(0, 3.0, NAN));    // poor at once, not stored
  EXPECT_TRUE(agg.Add(0, 3.0));
  EXPECT_FALSE(agg.Add(0, 3.0));  // storage full (8 stored: the 5 mm one takes a place)
  EXPECT_FALSE(agg.Add(2, 3.0));
  EXPECT_FALSE(agg.Add(-1, 3.0));
  EXPECT_EQ(agg.overflow(), 1u);
  EXPECT_EQ(agg.out_of_range(), 2u);
  AggregateSummary summary;
  const auto seg = agg.Finish(&summary);
  EXPECT_DOUBLE_EQ(summary.quality_median_mm, 0.5);  // 6 at 0.5, 1 at 0 and 1 at 5 mm
  EXPECT_DOUBLE_EQ(summary.quality_gate_mm, 1.5);    // max(1.0, 0.5 + 1.0)
  EXPECT_EQ(summary.observations, 8);
  EXPECT_EQ(summary.poor, 3);
  EXPECT_EQ(seg[0].poor, 3);
  EXPECT_EQ(seg[0].count, 7);
  EXPECT_EQ(seg[0].rejected, 0);
  EXPECT_EQ(seg[0].total, 11);
  EXPECT_NEAR(seg[0].height, (6 * 3.0 + 0.15 + 3.0) / 7, 1e-12);
  agg.Reset();
  EXPECT_EQ(agg.Finish()[0].total, 0);
  const AggregateSummary empty = agg.Summary();
  EXPECT_TRUE(std::isnan(empty.quality_median_mm));
  EXPECT_DOUBLE_EQ(empty.quality_gate_mm, 1.0);
  EXPECT_EQ(empty.observations, 0);
  EXPECT_THROW(SegmentAggregator(0), InvalidArgument);
  o.reject_k = 0;
  EXPECT_THROW(SegmentAggregator(1, o), InvalidArgument);
}

// A layer like CH's (a hand-eye calibration error): every ray misses the torch axis by 2.5 +- 0.1 mm,
// over max_quality. Heights per segment 10 + s + small deterministic noise.
constexpr int kSteadySegments = 10, kSteadyPerSegment = 20;

double SteadyHeight(int s, int i) { return 10.0 + s + 0.02 * ((i * 7) % 11 - 5); }
double SteadyQuality(int s, int i) { return 2.5 + 0.1 * std::sin(1.3 * i + 0.7 * s); }

TEST(SegmentAggregator, QualityGateFollowsTheLayersSteadyMiss) {
  SegmentAggregator agg(kSteadySegments);  // default max_quality 2.0, quality_excess 1.0
  std::vector<double> sum(kSteadySegments, 0.0);
  for (int s = 0; s < kSteadySegments; ++s)
    for (int i = 0; i < kSteadyPerSegment; ++i) {
      ASSERT_GT(SteadyQuality(s, i), 2.0);
      ASSERT_TRUE(agg.Add(s, SteadyHeight(s, i), SteadyQuality(s, i)));
      sum[s] += SteadyHeight(s, i);
    }
  AggregateSummary summary;
  const auto seg = agg.Finish(&summary);
  EXPECT_NEAR(summary.quality_median_mm, 2.5, 0.1);
  EXPECT_NEAR(summary.quality_gate_mm, summary.quality_median_mm + 1.0, 1e-12);
  EXPECT_EQ(summary.observations, kSteadySegments * kSteadyPerSegment);
  EXPECT_EQ(summary.poor, 0);
  for (int s = 0; s < kSteadySegments; ++s) {
    ASSERT_FALSE(seg[s].missing) << s;  // with the fixed 2 mm gate every segment was missing
    EXPECT_EQ(seg[s].count, kSteadyPerSegment);
    EXPECT_EQ(seg[s].poor, 0);
    EXPECT_EQ(seg[s].rejected, 0);
    EXPECT_NEAR(seg[s].height, sum[s] / kSteadyPerSegment, 1e-12);
  }
}

TEST(SegmentAggregator, QualityGateDropsAFarMissInASteadyMissLayer) {
  SegmentAggregatorOptions o;
  o.reject_k = 1e6;  // no outlier rejection: only the quality gate can drop the wild reading
  SegmentAggregator agg(kSteadySegments, o);
  double sum3 = 0.0;
  for (int s = 0; s < kSteadySegments; ++s)
    for (int i = 0; i < kSteadyPerSegment; ++i) {
      agg.Add(s, SteadyHeight(s, i), SteadyQuality(s, i));
      if (s == 3) sum3 += SteadyHeight(s, i);
    }
  agg.Add(3, 60.0, 5.0);  // spatter: 5 mm off the axis, 47 mm too high
  AggregateSummary summary;
  const auto seg = agg.Finish(&summary);
  EXPECT_EQ(summary.poor, 1);
  EXPECT_LT(summary.quality_gate_mm, 5.0);
  ASSERT_FALSE(seg[3].missing);
  EXPECT_EQ(seg[3].poor, 1);
  EXPECT_EQ(seg[3].count, kSteadyPerSegment);
  EXPECT_EQ(seg[3].total, kSteadyPerSegment + 1);
  EXPECT_NEAR(seg[3].height, sum3 / kSteadyPerSegment, 1e-12);
}

TEST(SegmentAggregator, SmallSteadyMissKeepsTheMaxQualityGate) {
  // OC/OH-like layer: the rays miss by 0.7 mm; the gate stays at max_quality = 2.0 mm.
  SegmentAggregator agg(3);
  for (int s = 0; s < 3; ++s)
    for (int i = 0; i < 10; ++i) agg.Add(s, 5.0 + 0.01 * i, 0.7 + 0.01 * (i % 3));
  agg.Add(1, 5.05, 2.5);  // a plausible height, but the ray misses by 2.5 mm > 2.0 mm: poor as before
  agg.Add(1, 5.05, 2.0);  // exactly at the gate: kept
  for (int i = 0; i < 6; ++i) agg.Add(2, 5.0, 3.0);  // a stretch of far misses is not rescued
  AggregateSummary summary;
  const auto seg = agg.Finish(&summary);
  EXPECT_NEAR(summary.quality_median_mm, 0.71, 1e-12);
  EXPECT_DOUBLE_EQ(summary.quality_gate_mm, 2.0);
  EXPECT_EQ(seg[0].poor, 0);
  EXPECT_EQ(seg[1].poor, 1);
  EXPECT_EQ(seg[1].count, 11);
  EXPECT_EQ(seg[2].poor, 6);
  EXPECT_EQ(seg[2].count, 10);
  EXPECT_EQ(summary.poor, 7);
}

TEST(SegmentAggregator, QualityExcessMustBePositive) {
  SegmentAggregatorOptions o;
  for (double excess : {0.0, -1.0, static_cast<double>(NAN)}) {
    o.quality_excess = excess;
    EXPECT_THROW(o.Validate(), InvalidArgument) << excess;
    EXPECT_THROW(SegmentAggregator(1, o), InvalidArgument) << excess;
  }
  o.quality_excess = 0.5;
  EXPECT_NO_THROW(SegmentAggregator(1, o));
}

}  // namespace
}  // namespace arcloop
