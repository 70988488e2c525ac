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

void IrRasterizer::Draw(const IrBlob& b) {
  if (!std::isfinite(b.u0) || !std::isfinite(b.v0) || std::abs(b.u0) > 1e6 || std::abs(b.v0) > 1e6) return;
  const bool halo = b.halo != 0.0;
  // the reference: rad = int(max(su, sv) * reach + (r0 * 6 if halo else 0)) + 2; int() truncates to 0
  const double span = std::max(b.sigma_u, b.sigma_v) * b.reach + (halo ? b.halo_radius * 6.0 : 0.0);
  if (!(span >= 0.0) || span > 1e6) return;
  const int rad = static_cast<int>(span) + 2;
  const int iu = static_cast<int>(b.u0), iv = static_cast<int>(b.v0);
  const int ul = std::max(iu - rad, 0), ur = std::min(iu + rad + 1, width_);
  const int vl = std::max(iv - rad, 0), vr = std::min(iv + rad + 1, height_);
  if (ul >= ur || vl >= vr) return;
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
    const double* gu = gu_.data();
    const double* du2 = du2_.data();
    if (halo) {
      for (int k = 0; k < nu; ++k) {
        const double t = 1.0 / (1.0 + (du2[k] + dv2) * inv_r2);
        row[k] = static_cast<float>(static_cast<double>(row[k]) + (gv * gu[k] + b.halo * (t * std::sqrt(t))));
      }
    } else {
      for (int k = 0; k < nu; ++k) row[k] = static_cast<float>(static_cast<double>(row[k]) + gv * gu[k]);
    }
  }
}

IrRasterStatus IrRasterizer::Render(const float* background, std::size_t background_size, const IrBlob* blobs,
                                    std::size_t n_blobs, double saturation, std::uint16_t* out,
                                    std::size_t out_size) {
  if (background_size != frame_.size() || out_size != frame_.size() || background == nullptr || out == nullptr)
    return IrRasterStatus::kBadSize;
  std::copy(background, background + background_size, frame_.begin());
  for (std::size_t k = 0; k < n_blobs; ++k) Draw(blobs[k]);
  // np.clip(img, 0, saturation).astype(uint16): clip in float32, then truncate toward zero
  const float hi = static_cast<float>(saturation);
  for (std::size_t i = 0; i < frame_.size(); ++i) {
    const float x = frame_[i];
    const float c = x > hi ? hi : (x > 0.0f ? x : 0.0f);   // NaN -> 0
    out[i] = static_cast<std::uint16_t>(c);
  }
  return IrRasterStatus::kOk;
}

}  // namespace arcloop
