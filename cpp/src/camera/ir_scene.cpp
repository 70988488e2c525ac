#include "arcloop/camera/ir_scene.h"

#include <algorithm>
#include <cmath>

namespace arcloop {

namespace {

constexpr double kTwoPi = 2.0 * 3.141592653589793;  // math.pi's value: the reference computes 2.0 * math.pi

// Appends `b` when there is room (the caller sizes `out` for every blob a frame can have).
inline void Put(IrBlob* out, std::size_t capacity, std::size_t* n, const IrBlob& b) {
  if (*n < capacity) out[*n] = b;
  ++*n;
}

}  // namespace

std::size_t PoissonByInversion(double mean, double u, std::size_t cap) {
  // the smallest k with u < P(N <= k)
  double p = std::exp(-mean);
  double cdf = p;
  std::size_t k = 0;
  while (u >= cdf && k < cap) {
    ++k;
    p *= mean / static_cast<double>(k);
    cdf += p;
  }
  return k;
}

IrSceneDecision DecideIrScene(const IrSceneConfig& c, const IrSceneInput& in, const double* uni,
                              std::size_t n_backgrounds, const IrBlob* trail, std::size_t n_trail, IrBlob* out,
                              std::size_t capacity) {
  IrSceneDecision d;
  std::size_t n = 0;
  const std::size_t n_bg = std::max<std::size_t>(n_backgrounds, 1);
  d.background = std::min(static_cast<std::size_t>(uni[0] * static_cast<double>(n_bg)), n_bg - 1);
  const double u = in.arc_uv.x(), v = in.arc_uv.y();
  const bool uv_ok = std::isfinite(u) && std::isfinite(v);
  // part glow: a broad, faint warm region around the work (scales with hotness)
  if (uv_ok && c.part_glow_counts > 0.0)
    Put(out, capacity, &n, IrBlob{u, v + 6.0, c.part_glow_counts * std::min(std::max(in.hotness, 0.0), 2.0), 18.0,
                                  10.0, 0.0, 1.0, 3.0});
  for (std::size_t k = 0; k < n_trail; ++k) Put(out, capacity, &n, trail[k]);
  d.visible = in.arc_on && uni[1] >= c.arc_invisible_probability && uv_ok;
  if (d.visible) {
    const double z = std::sqrt(-2.0 * std::log(1.0 - uni[2])) * std::cos(kTwoPi * uni[3]);
    double peak = c.core_peak_counts * (1.0 + c.peak_jitter * z);
    if (c.saturation_probability > 0.0 && uni[4] < c.saturation_probability)
      peak = c.saturation_counts * c.saturation_gain;
    const double mu = in.mirror_uv.x(), mv = in.mirror_uv.y();
    if (c.reflection_fraction > 0.0 && std::isfinite(mu) && std::isfinite(mv)) {
      // drawn first: under the arc where the two overlap; the pool's surface flickers too
      const double amp = std::min(peak, c.core_peak_counts) * c.reflection_fraction * (0.5 + uni[5]);
      Put(out, capacity, &n, IrBlob{mu, mv, amp, c.core_sigma_u_px * 1.3, c.core_sigma_v_px * 0.8, 0.0, 1.0, 4.0});
    }
    Put(out, capacity, &n,
        IrBlob{u, v, peak, c.core_sigma_u_px, c.core_sigma_v_px, c.halo_counts, c.halo_radius_px, 4.0});
    const std::size_t drops = PoissonByInversion(c.spatter_per_frame, uni[6], kIrSceneMaxSpatter);
    for (std::size_t k = 0; k < drops; ++k) {
      const double* s = uni + 8 + 4 * k;
      const double r = c.spatter_radius_px * std::sqrt(s[0]) + 8.0;
      const double ang = kTwoPi * s[1];
      const double size = 0.4 + 0.3 * s[2];
      Put(out, capacity, &n,
          IrBlob{u + r * std::cos(ang), v + r * std::sin(ang), peak * (0.5 + 0.6 * s[3]), size, size, 0.0, 1.0, 3.0});
    }
  }
  d.delivered = uni[7] >= c.dropout_probability;
  d.n_blobs = std::min(n, capacity);
  return d;
}

}  // namespace arcloop
