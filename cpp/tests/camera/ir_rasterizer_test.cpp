// IrRasterizer against a direct evaluation of the blob formula (double precision) and its edge cases.
#include "arcloop/camera/ir_rasterizer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

constexpr int kW = 64, kH = 48;

TEST(IrRasterizer, GaussianAndHaloMatchTheFormula) {
  IrRasterizer r(kW, kH);
  std::vector<float> bg(kW * kH, 1000.0f);
  std::vector<std::uint16_t> out(kW * kH);
  const IrBlob b{30.3, 20.6, 20000.0, 2.2, 3.0, 2500.0, 5.0, 4.0};
  ASSERT_EQ(r.Render(bg.data(), bg.size(), &b, 1, 65535.0, out.data(), out.size()), IrRasterStatus::kOk);
  const int rad = static_cast<int>(3.0 * 4.0 + 30.0) + 2;
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      const bool inside = std::abs(u - 30) <= rad && std::abs(v - 20) <= rad;
      const double du = u - b.u0, dv = v - b.v0;
      const double want = 1000.0 + (inside ? b.amp * std::exp(-0.5 * (du * du / 4.84 + dv * dv / 9.0)) +
                                                 b.halo * std::pow(1.0 + (du * du + dv * dv) / 25.0, -1.5)
                                           : 0.0);
      EXPECT_NEAR(out[v * kW + u], std::floor(want), 1.0) << u << "," << v;
    }
  }
}

TEST(IrRasterizer, ClipsTruncatesAndSkipsBlobsOffTheFrame) {
  IrRasterizer r(kW, kH);
  std::vector<float> bg(kW * kH, 7.9f);
  bg[0] = -5.0f;
  bg[1] = 70000.0f;
  std::vector<std::uint16_t> out(kW * kH);
  const IrBlob blobs[] = {{NAN, 3.0, 1e4, 1, 1, 0, 1, 3}, {1e9, 3.0, 1e4, 1, 1, 0, 1, 3},
                          {-500.0, 10.0, 1e4, 1, 1, 0, 1, 3}};
  ASSERT_EQ(r.Render(bg.data(), bg.size(), blobs, 3, 65535.0, out.data(), out.size()), IrRasterStatus::kOk);
  EXPECT_EQ(out[0], 0);
  EXPECT_EQ(out[1], 65535);
  for (int i = 2; i < kW * kH; ++i) ASSERT_EQ(out[i], 7) << i;   // truncated, nothing drawn
}

TEST(IrRasterizer, WrongSizesAreReportedNotThrown) {
  IrRasterizer r(kW, kH);
  std::vector<float> bg(kW * kH - 1);
  std::vector<std::uint16_t> out(kW * kH);
  EXPECT_EQ(r.Render(bg.data(), bg.size(), nullptr, 0, 65535.0, out.data(), out.size()), IrRasterStatus::kBadSize);
  EXPECT_THROW(IrRasterizer(0, 10), InvalidArgument);
  EXPECT_THROW(IrRasterizer(10, 5000), InvalidArgument);
}

TEST(IrRasterizer, RenderOnAHeldBackgroundIsRenderToTheBit) {
  // held backgrounds, blobs drawn only in their box: the same pixels as drawing the whole frame, for
  // blobs that overlap, reach the edges, saturate, and none at all; the background's own clip too
  IrRasterizer a(kW, kH), b(kW, kH);
  std::vector<float> stack(3 * kW * kH);
  for (std::size_t i = 0; i < stack.size(); ++i) stack[i] = static_cast<float>(900.0 + 37.3 * std::sin(0.7 * i));
  stack[5] = -3.0f;                 // clipped to 0
  stack[kW * kH + 7] = 70000.5f;    // clipped to the saturation
  const double sat = 60000.0;
  b.SetBackgrounds(stack.data(), stack.size(), 3, sat);
  ASSERT_EQ(b.background_count(), 3u);
  const std::vector<std::vector<IrBlob>> frames = {
      {},
      {{30.3, 20.6, 20000.0, 2.2, 3.0, 2500.0, 5.0, 4.0}, {33.0, 26.0, 600.0, 18.0, 10.0, 0.0, 1.0, 3.0}},
      {{0.2, 47.9, 90000.0, 1.0, 1.0, 0.0, 1.0, 3.0}, {63.0, 0.0, 4000.0, 0.5, 0.7, 0.0, 1.0, 3.0},
       {NAN, 1.0, 1e4, 1.0, 1.0, 0.0, 1.0, 3.0}, {-400.0, 3.0, 1e4, 1.0, 1.0, 0.0, 1.0, 3.0}}};
  std::vector<std::uint16_t> want(kW * kH), got(kW * kH);
  for (std::size_t bg = 0; bg < 3; ++bg) {
    for (const auto& blobs : frames) {
      ASSERT_EQ(a.Render(stack.data() + bg * kW * kH, kW * kH, blobs.data(), blobs.size(), sat, want.data(),
                         want.size()),
                IrRasterStatus::kOk);
      // the work frame of the last call is stale outside the new box: drawn twice to catch a leak
      for (int twice = 0; twice < 2; ++twice) {
        ASSERT_EQ(b.RenderOn(bg, blobs.data(), blobs.size(), got.data(), got.size()), IrRasterStatus::kOk);
        ASSERT_EQ(got, want) << "background " << bg << ", " << blobs.size() << " blobs";
      }
    }
  }
  ASSERT_EQ(b.RenderOn(0, nullptr, 0, got.data(), got.size()), IrRasterStatus::kOk);
  EXPECT_EQ(got[5], 0);
  ASSERT_EQ(b.RenderOn(1, nullptr, 0, got.data(), got.size()), IrRasterStatus::kOk);
  EXPECT_EQ(got[7], 60000);
  EXPECT_EQ(b.RenderOn(3, nullptr, 0, got.data(), got.size()), IrRasterStatus::kNoBackground);
  EXPECT_EQ(b.RenderOn(0, nullptr, 0, got.data(), got.size() - 1), IrRasterStatus::kBadSize);
  EXPECT_EQ(IrRasterizer(kW, kH).RenderOn(0, nullptr, 0, got.data(), got.size()), IrRasterStatus::kNoBackground);
  EXPECT_THROW(b.SetBackgrounds(stack.data(), stack.size() - 1, 3, sat), InvalidArgument);
  EXPECT_THROW(b.SetBackgrounds(stack.data(), 0, 0, sat), InvalidArgument);
  EXPECT_THROW(b.SetBackgrounds(stack.data(), stack.size(), 3, 0.0), InvalidArgument);
}

}  // namespace
}  // namespace arcloop
