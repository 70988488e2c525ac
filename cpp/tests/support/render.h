#pragma once
// Synthetic IR frames for the flame tests: a Gaussian "arc" at a known sub-pixel position
// (evaluated at pixel centres, OpenCV's convention), background, a warm part, noise, spatter,
// saturation and reflections. Deterministic (seeded cv::RNG).
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace arcloop::testing {

struct FlameScene {
  int width = 320;
  int height = 240;
  int depth = CV_16U;           // CV_16U (raw counts) or CV_8U
  double u = 160.3, v = 120.7;  // true arc centre (px)
  double sigma_u = 6.0, sigma_v = 9.0;  // arc size (px)
  double peak = 40000.0;        // arc peak above background (frame units; clipped to the type's max)
  bool arc_on = true;
  double background = 6000.0;   // cold scene (frame units)
  double part_glow = 2500.0;    // warm part: a smooth band starting ~40 px below the arc
  double noise_sigma = 0.0;     // Gaussian read noise (frame units)
  std::uint64_t seed = 1;
};

inline double TypeMax(int depth) { return depth == CV_16U ? 65535.0 : 255.0; }

/// Renders the scene into a double image (before clipping).
inline cv::Mat RenderDouble(const FlameScene& s) {
  cv::Mat img(s.height, s.width, CV_64F);
  for (int r = 0; r < s.height; ++r) {
    double* row = img.ptr<double>(r);
    for (int c = 0; c < s.width; ++c) {
      double value = s.background;
      value += s.part_glow / (1.0 + std::exp(-(r - s.v - 40.0) / 6.0));
      if (s.arc_on) {
        const double du = (c - s.u) / s.sigma_u, dv = (r - s.v) / s.sigma_v;
        value += s.peak * std::exp(-0.5 * (du * du + dv * dv));
      }
      row[c] = value;
    }
  }
  if (s.noise_sigma > 0) {
    cv::Mat noise(s.height, s.width, CV_64F);
    cv::RNG rng(s.seed);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, s.noise_sigma);
    img += noise;
  }
  return img;
}

/// Adds a filled disc of `value` (replaces pixels) centred at (u, v) with radius r (px).
inline void AddDisc(cv::Mat* img, double u, double v, double r, double value) {
  for (int y = std::max(0, int(v - r - 1)); y <= std::min(img->rows - 1, int(v + r + 1)); ++y)
    for (int x = std::max(0, int(u - r - 1)); x <= std::min(img->cols - 1, int(u + r + 1)); ++x)
      if ((x - u) * (x - u) + (y - v) * (y - v) <= r * r) img->at<double>(y, x) = value;
}

/// Sets a w x h block of pixels with top-left (x, y) to `value`.
inline void AddBlock(cv::Mat* img, int x, int y, int w, int h, double value) {
  (*img)(cv::Rect(x, y, w, h)).setTo(value);
}

/// Clips to the type's range and converts.
inline cv::Mat ToFrame(const cv::Mat& img, int depth) {
  cv::Mat clipped = cv::max(cv::min(img, TypeMax(depth)), 0.0);
  cv::Mat out;
  clipped.convertTo(out, depth);  // rounds
  return out;
}

inline cv::Mat Render(const FlameScene& s) { return ToFrame(RenderDouble(s), s.depth); }

}  // namespace arcloop::testing
