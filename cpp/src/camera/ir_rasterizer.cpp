#include "arcloop/camera/ir_rasterizer.h"

#include <algorithm>
#include <cmath>

#include "arcloop/util/throw.h"

namespace arcloop {

IrRasterizer::IrRasterizer(int width, int height) : width_(width), height_(height) {
  ARCLOOP_THROW_UNLESS(width >= 1 && width <= 4096 && height >= 1 && height <= 4096,
                       "IrRasterizer: frame size ", width, "x", height, " outside 1..4096");
  frame_.assign(static_cast<std::size_t>(width) * static_cast<std::size_t>(height), 0.0f);
  gu_.assign(static_cast<std::size_t>(width), 0.0);
  du2_.assign(static_cast<std::size_t>(width), 0.0);
}

namespace {

// np.clip(x, 0, hi).astype(uint16): clip in float32, then truncate toward zero (NaN -> 0)
inline std::uint16_t ClipCount(float x, float hi) {
  const float c = x > hi ? hi : (x > 0.0f ? x : 0.0f);
  return static_cast<std::uint16_t>(c);
}

// The row loops, also built for AVX2 and picked at load time where the CPU has it (GCC's function
// multiversioning): four doubles per instruction instead of two. AVX2 without FMA: the compiler cannot
// fuse a multiply and an add, so every pixel is rounded as the reference rounds it, on any CPU.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define ARCLOOP_ROW_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define ARCLOOP_ROW_CLONES
#endif

// row[k] += gv gu[k] (in double, stored as float32)
ARCLOOP_ROW_CLONES void AddGaussianRow(float* row, const double* gu, double gv, int n) {
  for (int k = 0; k < n; ++k) row[k] = static_cast<float>(static_cast<double>(row[k]) + gv * gu[k]);
}

// row[k] += gv gu[k] + halo t^1.5, t = 1 / (1 + (du2[k] + dv2) inv_r2)
ARCLOOP_ROW_CLONES void AddGaussianHaloRow(float* row, const double* gu, const double* du2, double gv, double dv2,
                                           double inv_r2, double halo, int n) {
  for (int k = 0; k < n; ++k) {
    const double t = 1.0 / (1.0 + (du2[k] + dv2) * inv_r2);
    row[k] = static_cast<float>(static_cast<double>(row[k]) + (gv * gu[k] + halo * (t * std::sqrt(t))));
  }
}

ARCLOOP_ROW_CLONES void ClipRow(const float* in, std::uint16_t* out, std::size_t n, float hi) {
  for (std::size_t i = 0; i < n; ++i) out[i] = ClipCount(in[i], hi);
}

}  // namespace

bool IrRasterizer::Patch(const IrBlob& b, IrPatch* p) const {
  if (!std::isfinite(b.u0) || !std::isfinite(b.v0) || std::abs(b.u0) > 1e6 || std::abs(b.v0) > 1e6) return false;
  const bool halo = b.halo != 0.0;
  // the reference: rad = int(max(su, sv) * reach + (r0 * 6 if halo else 0)) + 2; int() truncates to 0
  const double span = std::max(b.sigma_u, b.sigma_v) * b.reach + (halo ? b.halo_radius * 6.0 : 0.0);
  if (!(span >= 0.0) || span > 1e6) return false;
  const int rad = static_cast<int>(span) + 2;
  const int iu = static_cast<int>(b.u0), iv = static_cast<int>(b.v0);
  p->u_begin = std::max(iu - rad, 0);
  p->u_end = std::min(iu + rad + 1, width_);
  p->v_begin = std::max(iv - rad, 0);
  p->v_end = std::min(iv + rad + 1, height_);
  return p->u_begin < p->u_end && p->v_begin < p->v_end;
}

void IrRasterizer::Draw(const IrBlob& b) {
  IrPatch patch;
  if (!Patch(b, &patch)) return;
  const bool halo = b.halo != 0.0;
  const int ul = patch.u_begin, ur = patch.u_end, vl = patch.v_begin, vr = patch.v_end;
  // The reference's patch is float64 (its centres are NumPy float64 scalars, which promote the float32
  // pixel grids), added into the float32 frame: frame = float32(double(frame) + patch). The Gaussian is
  // separable, exp(-(qu + qv)/2) = exp(-qu/2) exp(-qv/2): one exp per row and per column instead of per
  // pixel; the halo's x^-1.5 is (1/x) sqrt(1/x). Both agree with the reference to ~1e-16 relative.
  const double inv_r2 = 1.0 / (b.halo_radius * b.halo_radius);
  const int nu = ur - ul;
  for (int u = ul; u < ur; ++u) {
    const double du = static_cast<double>(u) - b.u0;
    gu_[static_cast<std::size_t>(u - ul)] = std::exp(-0.5 * ((du / b.sigma_u) * (du / b.sigma_u)));
    du2_[static_cast<std::size_t>(u - ul)] = du * du;
  }
  for (int v = vl; v < vr; ++v) {
    const double dv = static_cast<double>(v) - b.v0;
    const double gv = b.amp * std::exp(-0.5 * ((dv / b.sigma_v) * (dv / b.sigma_v)));
    const double dv2 = dv * dv;
    float* row = frame_.data() + static_cast<std::size_t>(v) * static_cast<std::size_t>(width_) + ul;
    if (halo)
      AddGaussianHaloRow(row, gu_.data(), du2_.data(), gv, dv2, inv_r2, b.halo, nu);
    else
      AddGaussianRow(row, gu_.data(), gv, nu);
  }
}

IrRasterStatus IrRasterizer::Render(const float* background, std::size_t background_size, const IrBlob* blobs,
                                    std::size_t n_blobs, double saturation, std::uint16_t* out,
                                    std::size_t out_size) {
  if (background_size != frame_.size() || out_size != frame_.size() || background == nullptr || out == nullptr)
    return IrRasterStatus::kBadSize;
  std::copy(background, background + background_size, frame_.begin());
  for (std::size_t k = 0; k < n_blobs; ++k) Draw(blobs[k]);
  ClipRow(frame_.data(), out, frame_.size(), static_cast<float>(saturation));
  return IrRasterStatus::kOk;
}

void IrRasterizer::SetBackgrounds(const float* frames, std::size_t size, std::size_t n_frames, double saturation) {
  const std::size_t n = frame_.size();
  ARCLOOP_THROW_UNLESS(n_frames >= 1 && size == n_frames * n && frames != nullptr, "IrRasterizer: ", n_frames,
                       " backgrounds of ", width_, "x", height_, " need ", n_frames * n, " values, got ", size);
  ARCLOOP_THROW_UNLESS(saturation > 0.0 && saturation <= 65535.0, "IrRasterizer: saturation ", saturation,
                       " outside (0, 65535]");
  backgrounds_.assign(frames, frames + size);
  saturation_ = static_cast<float>(saturation);
  clipped_.resize(size);
  for (std::size_t i = 0; i < size; ++i) clipped_[i] = ClipCount(backgrounds_[i], saturation_);
  n_backgrounds_ = n_frames;
}

IrRasterStatus IrRasterizer::RenderOn(std::size_t background, const IrBlob* blobs, std::size_t n_blobs,
                                      std::uint16_t* out, std::size_t out_size) {
  const std::size_t n = frame_.size();
  if (out_size != n || out == nullptr) return IrRasterStatus::kBadSize;
  if (background >= n_backgrounds_) return IrRasterStatus::kNoBackground;
  const float* bg = backgrounds_.data() + background * n;
  std::copy(clipped_.data() + background * n, clipped_.data() + (background + 1) * n, out);
  // Every pixel outside all patches is the clipped background already; inside the rectangle that holds
  // them all, the frame is drawn as Render draws it (background, then the blobs in order, then clip).
  IrPatch box{width_, 0, height_, 0};
  for (std::size_t k = 0; k < n_blobs; ++k) {
    IrPatch p;
    if (!Patch(blobs[k], &p)) continue;
    box.u_begin = std::min(box.u_begin, p.u_begin);
    box.u_end = std::max(box.u_end, p.u_end);
    box.v_begin = std::min(box.v_begin, p.v_begin);
    box.v_end = std::max(box.v_end, p.v_end);
  }
  if (box.u_begin >= box.u_end || box.v_begin >= box.v_end) return IrRasterStatus::kOk;
  const auto w = static_cast<std::size_t>(width_);
  const auto span = static_cast<std::size_t>(box.u_end - box.u_begin);
  for (int v = box.v_begin; v < box.v_end; ++v) {
    const std::size_t at = static_cast<std::size_t>(v) * w + static_cast<std::size_t>(box.u_begin);
    std::copy(bg + at, bg + at + span, frame_.data() + at);
  }
  for (std::size_t k = 0; k < n_blobs; ++k) Draw(blobs[k]);
  for (int v = box.v_begin; v < box.v_end; ++v) {
    const std::size_t at = static_cast<std::size_t>(v) * w + static_cast<std::size_t>(box.u_begin);
    ClipRow(frame_.data() + at, out + at, span, saturation_);
  }
  return IrRasterStatus::kOk;
}

}  // namespace arcloop
