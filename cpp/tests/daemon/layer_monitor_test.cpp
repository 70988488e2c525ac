// LayerMonitor on an in-memory bus (support/fake_bus.h): a layer armed with the daemon/layer payload,
// state packets and rendered IR frames of a known flame point in the real cell (support/cell_scene.h)
// pushed in, and what comes out on the bus checked: per-segment heights at job end, the segment of
// every observation from the job lines, frames without joint states, lost frames.
#include "arcloop/daemon/layer_monitor.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "arcloop/util/throw.h"
#include "../support/cell_scene.h"
#include "../support/fake_bus.h"
#include "../support/render.h"

namespace arcloop::daemon {
namespace {

using arcloop::testing::A320;
using arcloop::testing::CellScene;
using arcloop::testing::FakeBus;

constexpr double kStatePeriod = 0.004;     // s: the 250 Hz state stream
constexpr double kFramePeriod = 1.0 / 30;  // s: 30 fps
constexpr double kHeightOffset = 0.25;     // mm, subtracted from every height
constexpr int kLayer = 7;

// One state packet: the cell at joints q, the controller clock at t (ms), `line` running or not.
Dx200State StateAt(const CellJoints& q, double t, bool running, int line) {
  Dx200State s;
  s.clock = static_cast<std::int32_t>(std::lround(t * 1e3));
  s.flags = kDx200ServoOn | (running ? std::uint32_t{kDx200Running} : 0u);
  s.job_line = line;
  auto deg_e4 = [](double rad) { return static_cast<std::int32_t>(std::lround(rad * 180.0 / M_PI * 1e4)); };
  for (int j = 0; j < 6; ++j) {
    s.robot1_deg_e4[j] = deg_e4(q[j]);
    s.robot2_deg_e4[j] = deg_e4(q[6 + j]);
  }
  for (int j = 0; j < 2; ++j) s.station_deg_e4[j] = deg_e4(q[12 + j]);
  return s;
}

// A stretch of the job: `line` runs for `duration` s.
struct Move {
  int line;
  double duration;
};

class LayerMonitorTest : public ::testing::Test {
 protected:
  LayerMonitorTest() : keys_("test") {
    Eigen::Vector2d uv;
    EXPECT_TRUE(A320().ProjectOpenCV(scene_.X_WC, scene_.p_WM(), &uv));  // the renderer's projection
    arcloop::testing::FlameScene flame;
    flame.u = uv.x();
    flame.v = uv.y();
    flame.peak = 50000;
    frame_ = arcloop::testing::Render(flame);
    flame.arc_on = false;
    blank_ = arcloop::testing::Render(flame);
    // The daemon's heights: PolarFlattening of the flame point (the planner's convention), minus the offset.
    PolarFlattening polar;
    polar.p_PR_P = scene_.layer.p_PR_P;
    polar.axis_P = scene_.layer.axis_P;
    polar.theta = scene_.layer.angle;
    polar.base_thickness = 4.0;
    expected_height_ = polar.Height(scene_.p_PM_P) - kHeightOffset;
    options_.clock = FusionClock::kController;  // the twin's clocks: deterministic times
    options_.aggregation.min_count = 3;         // as the daemon sets it
    options_.queue_capacity = 128;
  }

  std::unique_ptr<LayerMonitor> MakeMonitor() {
    return std::make_unique<LayerMonitor>(bus_, keys_, scene_.model, A320(), options_);
  }

  // The daemon/layer query payload the sequencer sends (arcloop.loop.sequencer): segment k is driven by
  // job line lines[k] of job "L007".
  std::string LayerPayload(int layer, const std::vector<int>& lines) const {
    nlohmann::json segment_lines = nlohmann::json::array();
    for (int line : lines) segment_lines.push_back({"L007", line});
    nlohmann::json X_SP = nlohmann::json::array();
    for (int r = 0; r < 4; ++r) X_SP.push_back({r == 0 ? 1.0 : 0.0, r == 1 ? 1.0 : 0.0, r == 2 ? 1.0 : 0.0,
                                               r == 3 ? 1.0 : 0.0});
    const Eigen::Vector3d& p = scene_.layer.p_PR_P;
    return nlohmann::json{{"layer", layer},
                          {"job", "L007"},
                          {"segment_lines", segment_lines},
                          {"axis_point_mm", {p.x(), p.y(), p.z()}},
                          {"axis_dir", {0.0, 1.0, 0.0}},
                          {"layer_angle_rad", scene_.layer.angle},
                          {"base_thickness_mm", 4.0},
                          {"X_SP", X_SP},
                          {"height_offset_mm", kHeightOffset}}
        .dump();
  }

  // Arms a layer with `payload` and waits until the frame thread has taken it up: blank probe frames
  // (index -1, no flame) until one is processed as a frame of the layer, not between layers.
  nlohmann::json ArmLayer(LayerMonitor& monitor, const std::string& payload) {
    const nlohmann::json answer = monitor.BeginLayer(nlohmann::json::parse(payload));
    for (int attempt = 0; attempt < 100; ++attempt) {
      const nlohmann::json before = monitor.Stats();
      EXPECT_TRUE(monitor.queue().Push(blank_, 0.0, -1));
      EXPECT_TRUE(WaitForStat(monitor, "frames_processed", before.at("frames_processed").get<long>() + 1));
      if (monitor.Stats().at("frames_between_layers") == before.at("frames_between_layers")) return answer;
    }
    ADD_FAILURE() << "the frame thread did not take the layer up";
    return answer;
  }

  // The state stream while a job made of `moves` runs from t0 (s). Returns the time the job ends.
  double RunJob(LayerMonitor& monitor, const std::vector<Move>& moves, double t0 = 1.0) {
    double end = t0;
    for (const Move& m : moves) end += m.duration;
    size_t i = 0;
    double move_end = t0 + moves[0].duration;
    for (int n = 0; t0 + n * kStatePeriod < end - 1e-9; ++n) {
      const double t = t0 + n * kStatePeriod;
      while (i + 1 < moves.size() && t >= move_end - 1e-9) move_end += moves[++i].duration;
      monitor.OnState(0.0, StateAt(scene_.q, t, true, moves[i].line));
      last_state_t_ = t;
    }
    last_line_ = moves.back().line;
    return end;
  }

  // The state stream after the job ended at `end` (RUNNING off) for `idle` s: the layer finishes.
  void EndJob(LayerMonitor& monitor, double end, double idle = 0.2) {
    for (int n = 0; n * kStatePeriod < idle; ++n)
      monitor.OnState(0.0, StateAt(scene_.q, end + n * kStatePeriod, false, last_line_));
  }

  // Frames at (k + 0.5) frame periods after t0 (between the state samples, off the move boundaries)
  // until `end`, except those in `lost` (frames the camera did not deliver: the index advances).
  int PushFrames(LayerMonitor& monitor, double t0, double end, const std::vector<int>& lost = {}) {
    int pushed = 0;
    for (int k = 0; t0 + (k + 0.5) * kFramePeriod < end; ++k) {
      if (std::find(lost.begin(), lost.end(), k) != lost.end()) continue;
      EXPECT_TRUE(monitor.queue().Push(frame_, t0 + (k + 0.5) * kFramePeriod, k));
      ++pushed;
    }
    return pushed;
  }

  // Waits up to 10 s until the stats counter `name` reaches `value`.
  static bool WaitForStat(const LayerMonitor& monitor, const char* name, long value) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < deadline) {
      if (monitor.Stats().at(name).get<long>() >= value) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return false;
  }

  // The published heights of `layer` (waits up to 10 s).
  nlohmann::json PublishedHeights(int layer) {
    const auto p = bus_.WaitFor(keys_.LayerHeights(layer), 10.0);
    EXPECT_TRUE(p.has_value()) << "no heights for layer " << layer;
    if (!p) return {};
    EXPECT_EQ(p->delivery, Delivery::kReliable);
    return nlohmann::json::parse(p->payload);
  }

  // Every flame/observation published so far, the probe frames left out.
  std::vector<nlohmann::json> Observations() const {
    std::vector<nlohmann::json> out;
    for (const auto& p : bus_.Published(keys_.FlameObservation())) {
      const nlohmann::json batch = nlohmann::json::parse(p.payload);  // an array, oldest first
      EXPECT_TRUE(batch.is_array() && !batch.empty());
      for (const auto& o : batch)
        if (o.at("frame") != -1) out.push_back(o);
    }
    return out;
  }

  static long Stat(const LayerMonitor& monitor, const char* name) { return monitor.Stats().at(name).get<long>(); }

  CellScene scene_;
  FakeBus bus_;
  Keys keys_;
  LayerMonitorOptions options_;
  cv::Mat frame_;  // the flame at the scene's flame point
  cv::Mat blank_;  // no flame
  double expected_height_ = 0.0;
  double last_state_t_ = 0.0;
  int last_line_ = 0;
};

TEST(ObservationStatus, NamesAndPublishedValues) {
  EXPECT_STREQ(ToString(ObservationStatus::kNoFlame), "no_flame");
  EXPECT_STREQ(ToString(ObservationStatus::kFlame), "flame");
  EXPECT_STREQ(ToString(ObservationStatus::kHeight), "height");
  EXPECT_STREQ(ToString(ObservationStatus::kPoorHeight), "poor_height");
  // The values are the "status" of the flame/observation messages.
  EXPECT_EQ(static_cast<int>(ObservationStatus::kNoFlame), 0);
  EXPECT_EQ(static_cast<int>(ObservationStatus::kFlame), 1);
  EXPECT_EQ(static_cast<int>(ObservationStatus::kHeight), 2);
  EXPECT_EQ(static_cast<int>(ObservationStatus::kPoorHeight), 3);
}

TEST_F(LayerMonitorTest, ArmsALayerFromTheDaemonLayerPayload) {
  auto monitor = MakeMonitor();
  EXPECT_TRUE(bus_.Declared(keys_.LayerHeightsAll()));  // the heights queryable is up from the start
  const nlohmann::json answer = monitor->BeginLayer(nlohmann::json::parse(LayerPayload(kLayer, {10, 11, 12})));
  EXPECT_EQ(answer, (nlohmann::json{{"armed", kLayer}, {"segments", 3}}));
  EXPECT_FALSE(monitor->Heights(kLayer).has_value());  // armed, not finished

  // Each required field is named when missing; malformed ones are refused.
  for (const char* field : {"layer", "job", "segment_lines", "axis_point_mm", "axis_dir", "layer_angle_rad",
                            "base_thickness_mm", "X_SP"}) {
    nlohmann::json spec = nlohmann::json::parse(LayerPayload(kLayer, {10}));
    spec.erase(field);
    try {
      monitor->BeginLayer(spec);
      ADD_FAILURE() << "accepted a layer without " << field;
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  }
  nlohmann::json spec = nlohmann::json::parse(LayerPayload(kLayer, {10, 100000}));
  EXPECT_THROW(monitor->BeginLayer(spec), InvalidArgument);  // a job line out of range
  spec = nlohmann::json::parse(LayerPayload(kLayer, {}));
  EXPECT_THROW(monitor->BeginLayer(spec), InvalidArgument);  // no segments
  spec = nlohmann::json::parse(LayerPayload(kLayer, {10}));
  spec["X_SP"][0][0] = 2.0;
  EXPECT_THROW(monitor->BeginLayer(spec), InvalidArgument);  // not a rigid transform
  spec = nlohmann::json::parse(LayerPayload(kLayer, {10}));
  spec["axis_dir"] = {0.0, 0.0, 0.0};
  EXPECT_THROW(monitor->BeginLayer(spec), InvalidArgument);
  monitor->Stop();
}

TEST_F(LayerMonitorTest, JobEndPublishesPerSegmentHeights) {
  auto monitor = MakeMonitor();
  ArmLayer(*monitor, LayerPayload(kLayer, {10, 11, 12}));
  // Approach (line 2), three welding segments of 0.3 s (lines 10-12), retract (line 13), job end.
  const double end = RunJob(*monitor, {{2, 0.2}, {10, 0.3}, {11, 0.3}, {12, 0.3}, {13, 0.1}});
  const int frames = PushFrames(*monitor, 1.0, end);
  ASSERT_EQ(frames, 36);
  EndJob(*monitor, end);
  const nlohmann::json h = PublishedHeights(kLayer);
  ASSERT_FALSE(h.empty());
  EXPECT_EQ(h.at("layer"), kLayer);
  EXPECT_EQ(h.at("job"), "L007");
  EXPECT_EQ(h.at("segments"), 3);
  EXPECT_EQ(h.at("missing_segments"), 0);
  EXPECT_EQ(h.at("frames"), 36);        // frames with a flame while the layer was armed
  EXPECT_EQ(h.at("observations"), 27);  // of which in a welding segment
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(h.at("height_mm")[k].get<double>(), expected_height_, 0.15) << "segment " << k;
    EXPECT_EQ(h.at("count")[k], 9);
    EXPECT_EQ(h.at("missing")[k], false);
  }
  // The same answer on the layer's heights queryable; a layer never finished is an error reply.
  const std::vector<Reply> replies = bus_.Get(keys_.LayerHeights(kLayer), "", 1.0);
  ASSERT_EQ(replies.size(), 1u);
  EXPECT_TRUE(replies[0].ok);
  EXPECT_EQ(nlohmann::json::parse(replies[0].payload), h);
  const std::vector<Reply> none = bus_.Get(keys_.LayerHeights(kLayer + 1), "", 1.0);
  ASSERT_EQ(none.size(), 1u);
  EXPECT_FALSE(none[0].ok);
  const nlohmann::json stats = monitor->Stats();
  EXPECT_EQ(stats.at("layers_finished"), 1);
  EXPECT_EQ(stats.at("heights"), 27);
  EXPECT_EQ(stats.at("no_segment"), 9);  // approach and retract
  EXPECT_EQ(stats.at("no_joint_state"), 0);
  monitor->Stop();
}

// The camera robot's job ran just before; its last RUNNING packets (lines 1-3) are still in flight when the
// weld job's layer is armed. They must neither start nor end the layer: it ends when the weld job does.
TEST_F(LayerMonitorTest, TheJobBeforesLastRunningPacketsNeitherStartNorEndTheLayer) {
  auto monitor = MakeMonitor();
  ArmLayer(*monitor, LayerPayload(kLayer, {10, 11, 12}));
  const double cam_end = RunJob(*monitor, {{1, 0.05}, {3, 0.05}}, 0.5);  // the camera job's tail
  EndJob(*monitor, cam_end, 0.02);
  EXPECT_EQ(Stat(*monitor, "layers_finished"), 0);
  EXPECT_FALSE(bus_.WaitFor(keys_.LayerHeights(kLayer), 0.3).has_value()) << "published by the camera job's end";
  const double end = RunJob(*monitor, {{2, 0.2}, {10, 0.3}, {11, 0.3}, {12, 0.3}, {13, 0.1}});
  ASSERT_EQ(PushFrames(*monitor, 1.0, end), 36);
  EndJob(*monitor, end);
  const nlohmann::json h = PublishedHeights(kLayer);
  ASSERT_FALSE(h.empty());
  EXPECT_EQ(h.at("missing_segments"), 0);
  EXPECT_EQ(h.at("observations"), 27);
  monitor->Stop();
}

TEST_F(LayerMonitorTest, SegmentsFollowTheJobLinesThatDriveThem) {
  auto monitor = MakeMonitor();
  // Segment 0 is driven by line 12, segment 1 by line 10, segment 2 by line 11, segment 3 by a line
  // that never runs.
  ArmLayer(*monitor, LayerPayload(kLayer, {12, 10, 11, 30}));
  const double end = RunJob(*monitor, {{10, 0.2}, {11, 0.3}, {12, 0.4}});
  ASSERT_EQ(PushFrames(*monitor, 1.0, end), 27);
  EndJob(*monitor, end);
  const nlohmann::json h = PublishedHeights(kLayer);
  ASSERT_FALSE(h.empty());
  EXPECT_EQ(h.at("count"), (nlohmann::json{12, 6, 9, 0}));
  EXPECT_EQ(h.at("missing"), (nlohmann::json{false, false, false, true}));
  EXPECT_TRUE(h.at("height_mm")[3].is_null());  // missing is no reading, never zero
  // Every observation names the segment whose line ran at its time (all are in by now: the layer
  // finishes only once the queue is empty; the publish thread sends observations before heights).
  const std::vector<nlohmann::json> obs = Observations();
  ASSERT_EQ(obs.size(), 27u);
  for (const auto& o : obs) {
    const double t = o.at("t").get<double>() - 1.0;
    const int expected = t < 0.2 ? 1 : (t < 0.5 ? 2 : 0);
    EXPECT_EQ(o.at("status"), static_cast<int>(ObservationStatus::kHeight));
    EXPECT_EQ(o.at("layer"), kLayer);
    EXPECT_EQ(o.at("segment"), expected) << "frame at t = " << t + 1.0;
    EXPECT_NEAR(o.at("height_mm").get<double>(), expected_height_, 0.15);
  }
  monitor->Stop();
}

TEST_F(LayerMonitorTest, FramesWithoutJointStatesGiveNoHeight) {
  options_.max_joint_wait_s = 0.2;
  auto monitor = MakeMonitor();
  ArmLayer(*monitor, LayerPayload(kLayer, {10}));
  const long base = Stat(*monitor, "frames_processed");
  RunJob(*monitor, {{10, 1.0}});  // states from 1.0 s; the job keeps running
  const double t_last = last_state_t_;
  // 1. A frame older than every joint state kept (the state stream started after it): no height.
  ASSERT_TRUE(monitor->queue().Push(frame_, 0.5, 1));
  ASSERT_TRUE(WaitForStat(*monitor, "frames_processed", base + 1));
  EXPECT_EQ(Stat(*monitor, "no_joint_state"), 1);
  EXPECT_EQ(Stat(*monitor, "frames_waited_for_joints"), 0);  // an old frame does not wait
  // 2. A frame newer than the joint states: it waits for the stream, which catches up in time.
  ASSERT_TRUE(monitor->queue().Push(frame_, t_last + 0.05, 2));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_EQ(Stat(*monitor, "frames_processed"), base + 1);  // still waiting
  for (int n = 1; n * kStatePeriod < 0.1; ++n) monitor->OnState(0.0, StateAt(scene_.q, t_last + n * kStatePeriod, true, 10));
  ASSERT_TRUE(WaitForStat(*monitor, "frames_processed", base + 2));
  EXPECT_EQ(Stat(*monitor, "frames_waited_for_joints"), 1);
  EXPECT_EQ(Stat(*monitor, "heights"), 1);
  // 3. A frame the stream never reaches: it waits max_joint_wait_s, then goes without joints.
  ASSERT_TRUE(monitor->queue().Push(frame_, t_last + 10.0, 3));
  ASSERT_TRUE(WaitForStat(*monitor, "frames_processed", base + 3));
  EXPECT_EQ(Stat(*monitor, "no_joint_state"), 2);
  EXPECT_EQ(Stat(*monitor, "frames_waited_for_joints"), 2);
  EXPECT_EQ(Stat(*monitor, "heights"), 1);
  // Published: the flame without a height, the height (segment 0), the flame without a height.
  monitor->Stop();  // the publish thread sends what is left, then stops
  const std::vector<nlohmann::json> obs = Observations();
  ASSERT_EQ(obs.size(), 3u);
  EXPECT_EQ(obs[0].at("status"), static_cast<int>(ObservationStatus::kFlame));
  EXPECT_TRUE(obs[0].contains("u"));
  EXPECT_FALSE(obs[0].contains("height_mm"));
  EXPECT_EQ(obs[1].at("status"), static_cast<int>(ObservationStatus::kHeight));
  EXPECT_EQ(obs[1].at("segment"), 0);
  EXPECT_NEAR(obs[1].at("height_mm").get<double>(), expected_height_, 0.15);
  EXPECT_EQ(obs[2].at("status"), static_cast<int>(ObservationStatus::kFlame));
}

TEST_F(LayerMonitorTest, LostFramesLeaveASegmentMissingNotZero) {
  auto monitor = MakeMonitor();
  ArmLayer(*monitor, LayerPayload(kLayer, {10, 11, 12}));
  const double end = RunJob(*monitor, {{10, 0.3}, {11, 0.3}, {12, 0.3}});
  // Frames 0..8 fall in segment 0, 9..17 in segment 1, 18..26 in segment 2: one of segment 0 and
  // every one of segment 1 are lost on the way.
  const std::vector<int> lost = {4, 9, 10, 11, 12, 13, 14, 15, 16, 17};
  EXPECT_EQ(PushFrames(*monitor, 1.0, end, lost), 17);
  EndJob(*monitor, end);
  const nlohmann::json h = PublishedHeights(kLayer);
  ASSERT_FALSE(h.empty());
  EXPECT_EQ(h.at("frames"), 17);
  EXPECT_EQ(h.at("count"), (nlohmann::json{8, 0, 9}));
  EXPECT_EQ(h.at("missing"), (nlohmann::json{false, true, false}));
  EXPECT_EQ(h.at("missing_segments"), 1);
  EXPECT_TRUE(h.at("height_mm")[1].is_null());
  EXPECT_NEAR(h.at("height_mm")[0].get<double>(), expected_height_, 0.15);
  EXPECT_NEAR(h.at("height_mm")[2].get<double>(), expected_height_, 0.15);
  monitor->Stop();
}

TEST_F(LayerMonitorTest, ArmingAgainPublishesTheUnfinishedLayer) {
  auto monitor = MakeMonitor();
  ArmLayer(*monitor, LayerPayload(kLayer, {10, 11}));
  // The job never ran; the next layer is armed: the first is published with what it has (nothing).
  monitor->BeginLayer(nlohmann::json::parse(LayerPayload(kLayer + 1, {10, 11})));
  const nlohmann::json h = PublishedHeights(kLayer);
  ASSERT_FALSE(h.empty());
  EXPECT_EQ(h.at("missing_segments"), 2);
  EXPECT_EQ(h.at("observations"), 0);
  EXPECT_FALSE(monitor->Heights(kLayer + 1).has_value());
  monitor->Stop();
}

}  // namespace
}  // namespace arcloop::daemon
