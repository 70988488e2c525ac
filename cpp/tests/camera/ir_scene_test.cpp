// DecideIrScene against the closed forms of its draws (Box-Muller, Poisson by inversion) and its rules.
#include "arcloop/camera/ir_scene.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <limits>

namespace arcloop {
namespace {

std::array<double, kIrSceneUniforms> Uniforms(double value) {
  std::array<double, kIrSceneUniforms> u;
  u.fill(value);
  return u;
}

TEST(IrScene, PoissonByInversionIsTheQuantileFunction) {
  // P(N = 0) = e^-0.8 = 0.449329, P(N <= 1) = 0.808792, P(N <= 2) = 0.952577
  EXPECT_EQ(PoissonByInversion(0.8, 0.0, 16), 0u);
  EXPECT_EQ(PoissonByInversion(0.8, 0.4493, 16), 0u);
  EXPECT_EQ(PoissonByInversion(0.8, 0.4494, 16), 1u);
  EXPECT_EQ(PoissonByInversion(0.8, 0.8087, 16), 1u);
  EXPECT_EQ(PoissonByInversion(0.8, 0.8088, 16), 2u);
  EXPECT_EQ(PoissonByInversion(0.8, 0.95, 16), 2u);
  EXPECT_EQ(PoissonByInversion(0.8, 0.999999999, 3), 3u);   // capped
  EXPECT_EQ(PoissonByInversion(0.0, 0.999, 16), 0u);        // no spatter
}

TEST(IrScene, AVisibleArcHasGlowCoreAndItsDrawsInOrder) {
  IrSceneConfig c;
  c.reflection_fraction = 0.5;
  c.spatter_per_frame = 0.8;
  auto uni = Uniforms(0.5);
  uni[0] = 0.99;   // the last of 32 backgrounds
  uni[6] = 0.9;    // two droplets (0.8088 <= u < 0.9526)
  IrSceneInput in;
  in.arc_uv = {160.25, 120.5};
  in.mirror_uv = {161.0, 131.0};
  in.hotness = 3.0;   // the glow's hotness is capped at 2
  in.arc_on = true;
  std::array<IrBlob, kIrSceneMaxOwnBlobs> out;
  const IrSceneDecision d = DecideIrScene(c, in, uni.data(), 32, nullptr, 0, out.data(), out.size());
  EXPECT_EQ(d.background, 31u);
  EXPECT_TRUE(d.visible);
  EXPECT_TRUE(d.delivered);
  ASSERT_EQ(d.n_blobs, 5u);   // glow, reflection, core, two droplets
  EXPECT_DOUBLE_EQ(out[0].v0, 126.5);
  EXPECT_DOUBLE_EQ(out[0].amp, 1200.0);
  // Box-Muller at (0.5, 0.5): sqrt(-2 ln 0.5) cos(pi) = -1.17741
  const double peak = 22000.0 * (1.0 - 0.08 * std::sqrt(2.0 * std::log(2.0)));
  EXPECT_NEAR(out[2].amp, peak, 1e-9);
  EXPECT_DOUBLE_EQ(out[2].halo, 2500.0);
  EXPECT_NEAR(out[1].amp, peak * 0.5 * 1.0, 1e-9);   // min(peak, core peak) x fraction x (0.5 + 0.5)
  EXPECT_DOUBLE_EQ(out[1].sigma_u, 2.2 * 1.3);
  // droplet: r = 35 sqrt(0.5) + 8 at angle pi: to the left of the arc, 0.55 px, peak x 0.8
  EXPECT_NEAR(out[3].u0, 160.25 - (35.0 * std::sqrt(0.5) + 8.0), 1e-9);
  EXPECT_NEAR(out[3].v0, 120.5, 1e-9);
  EXPECT_DOUBLE_EQ(out[3].sigma_u, 0.4 + 0.3 * 0.5);
  EXPECT_NEAR(out[3].amp, peak * 0.8, 1e-9);
}

TEST(IrScene, InvisibleDroppedSaturatedAndOffTheSensor) {
  IrSceneConfig c;
  c.saturation_probability = 0.3;
  c.spatter_per_frame = 0.0;
  auto uni = Uniforms(0.5);
  IrSceneInput in;
  in.arc_uv = {100.0, 100.0};
  in.arc_on = true;
  std::array<IrBlob, kIrSceneMaxOwnBlobs> out;
  uni[4] = 0.1;   // a flash: the core's peak is the sensor's range x the gain
  uni[7] = 0.001; // a dropout
  IrSceneDecision d = DecideIrScene(c, in, uni.data(), 4, nullptr, 0, out.data(), out.size());
  EXPECT_FALSE(d.delivered);
  ASSERT_EQ(d.n_blobs, 2u);
  EXPECT_DOUBLE_EQ(out[1].amp, 65535.0 * 3.0);
  uni[1] = 0.001;   // below arc_invisible_probability: the arc is not drawn, the glow is
  d = DecideIrScene(c, in, uni.data(), 4, nullptr, 0, out.data(), out.size());
  EXPECT_FALSE(d.visible);
  EXPECT_EQ(d.n_blobs, 1u);
  in.arc_uv = {std::numeric_limits<double>::quiet_NaN(), 5.0};   // behind the camera: nothing at all
  uni = Uniforms(0.5);
  d = DecideIrScene(c, in, uni.data(), 4, nullptr, 0, out.data(), out.size());
  EXPECT_FALSE(d.visible);
  EXPECT_EQ(d.n_blobs, 0u);
}

TEST(IrScene, AFrameHasAtMostItsOwnBlobCount) {
  // every effect at once, the spatter at its cap: glow, reflection, core and kIrSceneMaxSpatter droplets
  IrSceneConfig c;
  c.reflection_fraction = 0.5;
  c.spatter_per_frame = 4.0;
  auto uni = Uniforms(0.5);
  uni[6] = 1.0 - 1e-12;
  IrSceneInput in;
  in.arc_uv = {100.0, 100.0};
  in.mirror_uv = {100.0, 110.0};
  in.arc_on = true;
  std::array<IrBlob, kIrSceneMaxOwnBlobs + 1> out;
  const IrSceneDecision d = DecideIrScene(c, in, uni.data(), 1, nullptr, 0, out.data(), out.size());
  EXPECT_EQ(d.n_blobs, kIrSceneMaxOwnBlobs);
}

TEST(IrScene, TrailFollowsTheGlowAndCapacityBounds) {
  IrSceneConfig c;
  const auto uni = Uniforms(0.5);
  IrSceneInput in;
  in.arc_uv = {50.0, 40.0};
  in.arc_on = true;
  const std::array<IrBlob, 2> trail{IrBlob{40.0, 40.0, 900.0, 2.0, 2.0, 0.0, 1.0, 3.0},
                                    IrBlob{30.0, 40.0, 500.0, 2.0, 2.0, 0.0, 1.0, 3.0}};
  std::array<IrBlob, 3> out;
  const IrSceneDecision d = DecideIrScene(c, in, uni.data(), 1, trail.data(), trail.size(), out.data(), out.size());
  EXPECT_EQ(d.n_blobs, 3u);          // glow, two trail blobs; the core did not fit
  EXPECT_DOUBLE_EQ(out[1].amp, 900.0);
  EXPECT_DOUBLE_EQ(out[2].u0, 30.0);
  EXPECT_EQ(d.background, 0u);
}

}  // namespace
}  // namespace arcloop
