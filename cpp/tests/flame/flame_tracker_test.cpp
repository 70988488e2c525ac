// FlameTracker on synthetic frames with a known arc centre, and on the 50 real 8-bit FLIR frames.
#include "arcloop/flame/flame_tracker.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "arcloop/util/throw.h"
#include "../support/render.h"

namespace arcloop {
namespace {

using testing::AddBlock;
using testing::AddDisc;
using testing::FlameScene;
using testing::Render;
using testing::RenderDouble;
using testing::ToFrame;

FlameTrackerOptions NoRoi() {
  FlameTrackerOptions o;
  o.roi_tracking = false;
  return o;
}

TEST(FlameTracker, CleanFrameCentroidWithinAFifthOfAPixel) {
  // 20 sub-pixel arc positions across the frame; the arc is symmetric, so its centre is the truth.
  // The binary centroid of a ~40 px component carries a digitisation error; on 8-bit frames the
  // integer grey levels make it coarser, so there the bound is on the RMS (max < 0.3 px).
  for (int depth : {CV_16U, CV_8U}) {
    for (auto centroid : {FlameCentroid::kBinary, FlameCentroid::kIntensityWeighted}) {
      double max_err = 0, sum_sq = 0;
      for (int k = 0; k < 20; ++k) {
        FlameScene s;
        s.depth = depth;
        if (depth == CV_8U) {
          s.background = 20;
          s.part_glow = 15;
          s.peak = 220;
        }
        s.u = 40.0 + 11.37 * k;
        s.v = 30.0 + 8.61 * k;
        FlameTrackerOptions o = NoRoi();
        o.centroid = centroid;
        FlameTracker tracker(o);
        FlameDetection d;
        ASSERT_EQ(tracker.Detect(Render(s), &d), FlameStatus::kDetected) << k;
        const double err = std::hypot(d.u - s.u, d.v - s.v);
        max_err = std::max(max_err, err);
        sum_sq += err * err;
        EXPECT_GT(d.area, 4);
        EXPECT_LE(d.bbox.x, d.u);
        EXPECT_GE(d.bbox.x + d.bbox.width, d.u);
        EXPECT_EQ(d.components, 1);
      }
      const double rms = std::sqrt(sum_sq / 20);
      std::printf("depth %s centroid %s: max error %.3f px, rms %.3f px\n", depth == CV_16U ? "16u" : "8u",
                  ToString(centroid).c_str(), max_err, rms);
      if (centroid == FlameCentroid::kIntensityWeighted) {
        EXPECT_LT(max_err, 0.05);
      } else if (depth == CV_8U) {
        EXPECT_LT(max_err, 0.3);
        EXPECT_LT(rms, 0.2);
      } else {
        EXPECT_LT(max_err, 0.2);
      }
    }
  }
}

TEST(FlameTracker, IntensityWeightedCentroidIsUnbiasedToo) {
  FlameTrackerOptions o = NoRoi();
  o.centroid = FlameCentroid::kIntensityWeighted;
  FlameTracker tracker(o);
  FlameScene s;
  s.u = 101.77;
  s.v = 88.21;
  FlameDetection d;
  ASSERT_EQ(tracker.Detect(Render(s), &d), FlameStatus::kDetected);
  EXPECT_LT(std::hypot(d.u - s.u, d.v - s.v), 0.05);
}

TEST(FlameTracker, NoiseSaturationSpatterAndReflections) {
  FlameScene s;
  s.u = 170.4;
  s.v = 101.6;
  s.peak = 120000;  // the arc core saturates at 65535
  s.noise_sigma = 150;
  cv::Mat img = RenderDouble(s);
  // Spatter: saturated specks of 1..4 px (area gate) and hot droplets of ~20 px, dimmer than the arc.
  AddBlock(&img, 30, 40, 1, 1, 65535);
  AddBlock(&img, 250, 200, 2, 2, 65535);
  AddBlock(&img, 200, 20, 4, 1, 65535);
  AddDisc(&img, 60.0, 190.0, 2.5, 0.83 * 65535);
  AddDisc(&img, 280.0, 30.0, 2.5, 0.81 * 65535);
  // Reflection on the part below the arc: large, hot but under 0.8 x max.
  for (int y = 140; y < 150; ++y)
    for (int x = 120; x < 230; ++x) img.at<double>(y, x) = 0.7 * 65535;
  const cv::Mat frame = ToFrame(img, CV_16U);
  FlameTracker tracker(NoRoi());
  FlameDetection d;
  ASSERT_EQ(tracker.Detect(frame, &d), FlameStatus::kDetected);
  EXPECT_EQ(d.peak_intensity, 65535);
  EXPECT_GE(d.components, 3);  // the droplets passed the area gate, the highest mean won
  EXPECT_LT(std::hypot(d.u - s.u, d.v - s.v), 0.3) << d.u << "," << d.v;

  // The largest-area rule would also pick the arc here; the brightest-peak rule ties on 65535 and
  // falls back to the higher mean: the saturated arc.
  for (auto rule : {FlameComponentRule::kLargestArea, FlameComponentRule::kBrightestPeak}) {
    FlameTrackerOptions o = NoRoi();
    o.rule = rule;
    FlameTracker t2(o);
    ASSERT_EQ(t2.Detect(frame, &d), FlameStatus::kDetected);
    EXPECT_LT(std::hypot(d.u - s.u, d.v - s.v), 0.3) << ToString(rule);
  }
}

TEST(FlameTracker, NearestToLastRejectsABrighterDroplet) {
  FlameScene s;
  s.u = 150.2;
  s.v = 110.9;
  FlameTrackerOptions o = NoRoi();
  o.rule = FlameComponentRule::kNearestToLast;
  FlameTracker tracker(o);
  FlameDetection d;
  ASSERT_EQ(tracker.Detect(Render(s), &d), FlameStatus::kDetected);
  // Next frame: a droplet far away whose mean is above the arc's (but under its peak, so the
  // threshold stays below the arc).
  cv::Mat img = RenderDouble(s);
  AddDisc(&img, 40.0, 40.0, 3.0, s.background + 0.98 * s.peak);
  const cv::Mat frame = ToFrame(img, CV_16U);
  ASSERT_EQ(tracker.Detect(frame, &d), FlameStatus::kDetected);
  EXPECT_LT(std::hypot(d.u - s.u, d.v - s.v), 0.3);
  // The lab's rule takes the droplet: that is the failure the option exists for.
  FlameTracker lab(NoRoi());
  ASSERT_EQ(lab.Detect(frame, &d), FlameStatus::kDetected);
  EXPECT_LT(std::hypot(d.u - 40.0, d.v - 40.0), 0.5);
}

TEST(FlameTracker, ArcOffAllZeroAllMaxGiveNoDetection) {
  FlameScene s;
  s.arc_on = false;
  s.part_glow = 3000;  // warm part, still below the 10000-count floor
  s.noise_sigma = 100;
  FlameTracker tracker;
  FlameDetection d;
  d.u = -1;
  EXPECT_EQ(tracker.Detect(Render(s), &d), FlameStatus::kNoHotPixels);
  EXPECT_EQ(d.u, -1);  // untouched
  EXPECT_EQ(tracker.Detect(cv::Mat::zeros(240, 320, CV_16U), &d), FlameStatus::kNoHotPixels);
  EXPECT_EQ(tracker.Detect(cv::Mat(240, 320, CV_16U, cv::Scalar(65535)), &d), FlameStatus::kNoComponent);
  EXPECT_EQ(tracker.Detect(cv::Mat::zeros(240, 320, CV_8U), &d), FlameStatus::kNoHotPixels);
  EXPECT_EQ(tracker.Detect(cv::Mat(240, 320, CV_8U, cv::Scalar(255)), &d), FlameStatus::kNoComponent);
  // 8-bit frame with a fixed (not min-max) scaling and the arc off: below the 8-bit floor.
  FlameScene s8 = s;
  s8.depth = CV_8U;
  s8.background = 40;
  s8.part_glow = 50;
  s8.noise_sigma = 3;
  EXPECT_EQ(tracker.Detect(Render(s8), &d), FlameStatus::kNoHotPixels);
  // Only specks below the area gate.
  cv::Mat img = RenderDouble(s);
  AddBlock(&img, 100, 100, 2, 2, 60000);
  AddBlock(&img, 200, 50, 1, 3, 60000);
  EXPECT_EQ(tracker.Detect(ToFrame(img, CV_16U), &d), FlameStatus::kNoComponent);
  EXPECT_FALSE(tracker.locked());
  EXPECT_EQ(tracker.stats().detections, 0u);
  EXPECT_EQ(tracker.stats().frames, 7u);
}

TEST(FlameTracker, RoiTrackingFollowsTheArcAndFallsBackWhenLost) {
  FlameTracker roi;         // default: ROI on
  FlameTracker full(NoRoi());
  FlameScene s;
  s.noise_sigma = 120;
  FlameDetection a, b;
  int from_roi = 0;
  for (int k = 0; k < 60; ++k) {
    s.u = 100 + 1.7 * k;  // arc moves ~2 px per frame
    s.v = 80 + 0.9 * k;
    s.seed = 100 + k;
    cv::Mat img = RenderDouble(s);
    // Droplets outside the ROI, dimmer than the arc (so the full frame's lab rule agrees).
    if (k % 7 == 3) AddDisc(&img, 300 - k, 220, 2.5, 0.85 * (s.background + s.peak));
    const cv::Mat frame = ToFrame(img, CV_16U);
    ASSERT_EQ(roi.Detect(frame, &a), FlameStatus::kDetected) << k;
    ASSERT_EQ(full.Detect(frame, &b), FlameStatus::kDetected) << k;
    EXPECT_LT(std::hypot(a.u - s.u, a.v - s.v), 0.3) << k;
    EXPECT_NEAR(a.u, b.u, 1e-9) << k;  // same component, same pixels
    EXPECT_NEAR(a.v, b.v, 1e-9) << k;
    from_roi += a.from_roi;
  }
  // Every frame after the first, except the one full-frame refresh after 30 ROI frames.
  EXPECT_EQ(roi.stats().roi_refreshes, 1u);
  EXPECT_EQ(from_roi, 58);
  EXPECT_EQ(roi.stats().roi_searches, 58u);
  EXPECT_EQ(roi.stats().roi_fallbacks, 0u);

  // A saturated droplet outside the ROI: it lifts the full-frame threshold above the arc, so the
  // lab's full-frame method loses the arc; the ROI keeps it.
  {
    cv::Mat img = RenderDouble(s);
    AddDisc(&img, 30.0, 200.0, 3.0, 65535);
    const cv::Mat frame = ToFrame(img, CV_16U);
    ASSERT_EQ(roi.Detect(frame, &a), FlameStatus::kDetected);
    EXPECT_TRUE(a.from_roi);
    EXPECT_LT(std::hypot(a.u - s.u, a.v - s.v), 0.3);
    ASSERT_EQ(full.Detect(frame, &b), FlameStatus::kDetected);
    EXPECT_LT(std::hypot(b.u - 30.0, b.v - 200.0), 0.5);
  }

  // The arc jumps across the frame: the ROI is empty (only the dim part glow), the full frame finds it.
  s.u = 40.5;
  s.v = 200.5;
  ASSERT_EQ(roi.Detect(Render(s), &a), FlameStatus::kDetected);
  EXPECT_FALSE(a.from_roi);
  EXPECT_EQ(roi.stats().roi_fallbacks, 1u);
  EXPECT_LT(std::hypot(a.u - s.u, a.v - s.v), 0.3);

  // The arc goes off: no detection, lock dropped; back on: found by the full frame.
  s.arc_on = false;
  EXPECT_EQ(roi.Detect(Render(s), &a), FlameStatus::kNoHotPixels);
  EXPECT_FALSE(roi.locked());
  s.arc_on = true;
  ASSERT_EQ(roi.Detect(Render(s), &a), FlameStatus::kDetected);
  EXPECT_FALSE(a.from_roi);
}

TEST(FlameTracker, RoiFallsBackWhenTheArcGrowsPastTheRoi) {
  FlameTrackerOptions o;
  o.roi_margin = 3;
  FlameTracker tracker(o);
  FlameScene s;
  s.sigma_u = 3;
  s.sigma_v = 3;
  FlameDetection d;
  ASSERT_EQ(tracker.Detect(Render(s), &d), FlameStatus::kDetected);
  s.sigma_u = 12;  // much wider now: the component hits the ROI's border
  s.sigma_v = 12;
  ASSERT_EQ(tracker.Detect(Render(s), &d), FlameStatus::kDetected);
  EXPECT_FALSE(d.from_roi);
  EXPECT_EQ(tracker.stats().roi_fallbacks, 1u);
  EXPECT_LT(std::hypot(d.u - s.u, d.v - s.v), 0.2);
}

TEST(FlameTracker, AcceptsStridedViewsAndRejectsBadFrames) {
  FlameScene s;
  s.width = 640;
  s.height = 512;
  s.u = 333.3;
  s.v = 222.2;
  const cv::Mat big = Render(s);
  FlameTracker tracker(NoRoi());
  FlameDetection d;
  ASSERT_EQ(tracker.Detect(big, &d), FlameStatus::kDetected);
  EXPECT_LT(std::hypot(d.u - s.u, d.v - s.v), 0.2);
  // A non-continuous view: coordinates are the view's.
  const cv::Mat view = big(cv::Rect(300, 200, 100, 80));
  ASSERT_FALSE(view.isContinuous());
  ASSERT_EQ(tracker.Detect(view, &d), FlameStatus::kDetected);
  EXPECT_LT(std::hypot(d.u - (s.u - 300), d.v - (s.v - 200)), 0.2);

  EXPECT_EQ(tracker.Detect(cv::Mat(), &d), FlameStatus::kInvalidFrame);
  EXPECT_EQ(tracker.Detect(cv::Mat::zeros(240, 320, CV_32F), &d), FlameStatus::kInvalidFrame);
  EXPECT_EQ(tracker.Detect(cv::Mat::zeros(240, 320, CV_16UC3), &d), FlameStatus::kInvalidFrame);
  EXPECT_EQ(tracker.Detect(cv::Mat::zeros(513, 640, CV_16U), &d), FlameStatus::kInvalidFrame);
  EXPECT_EQ(tracker.stats().invalid_frames, 4u);
}

TEST(FlameTracker, PathologicalFramesAreBoundedAndSafe) {
  // A hot checkerboard: 38400 one-pixel components (4-connected), more than the per-frame capacity.
  cv::Mat board(240, 320, CV_16U, cv::Scalar(5000));
  for (int r = 0; r < 240; ++r)
    for (int c = (r & 1); c < 320; c += 2) board.at<std::uint16_t>(r, c) = 60000;
  FlameTracker tracker(NoRoi());
  FlameDetection d;
  EXPECT_EQ(tracker.Detect(board, &d), FlameStatus::kNoComponent);
  EXPECT_GT(tracker.stats().labels_dropped, 30000u);
  // The same board with a real arc in one corner region: the arc is found among the dropped specks
  // only if it is labelled within capacity; put it first (top rows) so it is.
  FlameScene s;
  s.u = 60.2;
  s.v = 12.4;
  s.sigma_u = 3;
  s.sigma_v = 3;
  cv::Mat img = RenderDouble(s);
  for (int r = 40; r < 240; ++r)
    for (int c = (r & 1); c < 320; c += 2) img.at<double>(r, c) = 0.9 * (s.background + s.peak);
  ASSERT_EQ(tracker.Detect(ToFrame(img, CV_16U), &d), FlameStatus::kDetected);
  EXPECT_LT(std::hypot(d.u - s.u, d.v - s.v), 0.3);
}

TEST(FlameTracker, OptionsAreValidated) {
  FlameTrackerOptions o;
  o.ratio = 1.0;
  EXPECT_THROW(FlameTracker{o}, InvalidArgument);
  o = {};
  o.min_area = 0;
  EXPECT_THROW(FlameTracker{o}, InvalidArgument);
  o = {};
  o.max_area_fraction = 0;
  EXPECT_THROW(FlameTracker{o}, InvalidArgument);
  EXPECT_THROW(ParseFlameComponentRule("mean"), InvalidArgument);
  EXPECT_EQ(ParseFlameComponentRule("nearest_to_last"), FlameComponentRule::kNearestToLast);
  EXPECT_EQ(ParseFlameCentroid(ToString(FlameCentroid::kIntensityWeighted)), FlameCentroid::kIntensityWeighted);
}

// ---- the 50 real FLIR A320 frames (8-bit, min-max scaled, rotated; fixtures/ir_frames) -----------
struct TorchBox {
  std::string frame;
  double nozzle_u, nozzle_v;
};

std::vector<TorchBox> ReadTorchBoxes() {
  std::ifstream in(std::string(ARCLOOP_TEST_DATA_DIR) + "/ir_frames/aluminium/torch_boxes.csv");
  std::vector<TorchBox> rows;
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) f.push_back(cell);
    if (f.size() != 9) continue;
    rows.push_back({f[0], std::stod(f[7]), std::stod(f[8])});
  }
  return rows;
}

TEST(FlameTracker, RealAluminiumFramesLandBelowTheNozzleWithDefaultOptions) {
  const auto rows = ReadTorchBoxes();
  ASSERT_EQ(rows.size(), 50u);
  FlameTracker roi;  // defaults (ROI on): each frame twice, the second time from the ROI
  int in_window = 0;
  for (const auto& r : rows) {
    const cv::Mat frame = cv::imread(std::string(ARCLOOP_TEST_DATA_DIR) + "/ir_frames/aluminium/" + r.frame,
                                     cv::IMREAD_UNCHANGED);
    ASSERT_EQ(frame.type(), CV_8UC1) << r.frame;
    FlameTracker fresh;  // defaults
    FlameDetection d, ds;
    ASSERT_EQ(fresh.Detect(frame, &d), FlameStatus::kDetected) << r.frame;
    roi.Reset();  // the 50 frames are not one run: the arc jumps between them
    ASSERT_EQ(roi.Detect(frame, &ds), FlameStatus::kDetected) << r.frame;
    ASSERT_EQ(roi.Detect(frame, &ds), FlameStatus::kDetected) << r.frame;
    EXPECT_TRUE(ds.from_roi) << r.frame;
    const double du = d.u - r.nozzle_u, dv = d.v - r.nozzle_v;
    const bool ok = std::abs(du) <= 6 && dv >= 5 && dv <= 32;
    EXPECT_TRUE(ok) << r.frame << " du " << du << " dv " << dv;
    EXPECT_NEAR(ds.u, d.u, 1e-9) << r.frame;
    EXPECT_NEAR(ds.v, d.v, 1e-9) << r.frame;
    in_window += ok;
  }
  EXPECT_EQ(in_window, 50);
}

TEST(FlameTracker, RealFramesAnArcJumpWhileLockedIsCorrectedByTheRefresh) {
  // Frame 072 then 073: the arc jumps ~45 px (not physical in one run, but it shows the failure
  // mode): the ROI around 072's arc holds a hot bead of 073, which the ROI locks onto until the
  // periodic full-frame refresh.
  const auto rows = ReadTorchBoxes();
  auto load = [&](const std::string& name) {
    return cv::imread(std::string(ARCLOOP_TEST_DATA_DIR) + "/ir_frames/aluminium/" + name, cv::IMREAD_UNCHANGED);
  };
  const cv::Mat f72 = load("frame_072.png"), f73 = load("frame_073.png");
  double nozzle_u = 0, nozzle_v = 0;
  for (const auto& r : rows) {
    if (r.frame == "frame_073.png") {
      nozzle_u = r.nozzle_u;
      nozzle_v = r.nozzle_v;
    }
  }
  FlameTrackerOptions o;
  o.roi_refresh_frames = 5;
  FlameTracker tracker(o);
  FlameDetection d;
  ASSERT_EQ(tracker.Detect(f72, &d), FlameStatus::kDetected);
  int wrong = 0;
  for (int k = 0; k < 12; ++k) {
    ASSERT_EQ(tracker.Detect(f73, &d), FlameStatus::kDetected);
    const double du = d.u - nozzle_u, dv = d.v - nozzle_v;
    const bool ok = std::abs(du) <= 6 && dv >= 5 && dv <= 32;
    if (!ok) ++wrong;
    if (k >= 5) {
      EXPECT_TRUE(ok) << k;  // after the refresh it stays right
    }
  }
  EXPECT_GT(wrong, 0);   // the failure mode is real...
  EXPECT_LE(wrong, 5);   // ...and bounded by roi_refresh_frames
}

}  // namespace
}  // namespace arcloop
