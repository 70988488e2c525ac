// The twin's IR frame rasterizer: draws the blobs of one rendered IR scene (the arc's core and
// halo, the bead trail, the part glow, spatter) onto a background frame and converts it to the
// sensor's raw counts. The scene itself (what to draw, where, how bright; the random draws of
// flicker, spatter, dropouts) is decided by the Python renderer (arcloop/twin/renderer.py),
// which keeps a NumPy implementation of the same drawing as the reference; this is its fast path.
//
// Units: pixels (u = column, v = row, pixel centres at integers) and raw sensor counts.
// Arithmetic follows the reference: each blob's patch in double (the Gaussian factored into a row
// and a column term), added blob by blob into a float32 frame, so the two agree to the last count
// except where a last-bit difference meets a truncation edge (then by one count).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace arcloop {

// One additive blob: amp * exp(-((u-u0)^2/su^2 + (v-v0)^2/sv^2) / 2), plus, when halo > 0,
// halo * (1 + ((u-u0)^2 + (v-v0)^2) / r0^2)^-1.5, drawn on the square of half-width
// int(max(su, sv) * reach + (halo > 0 ? 6 r0 : 0)) + 2 pixels about (int(u0), int(v0)),
// clipped to the frame (the reference's patch).
struct IrBlob {
  double u0 = 0.0;           // centre column (px)
  double v0 = 0.0;           // centre row (px)
  double amp = 0.0;          // Gaussian peak (counts)
  double sigma_u = 1.0;      // Gaussian width (px), > 0
  double sigma_v = 1.0;      // Gaussian height (px), > 0
  double halo = 0.0;         // power-law halo amplitude (counts); 0: none
  double halo_radius = 1.0;  // halo scale r0 (px), > 0 when halo > 0
  double reach = 4.0;        // patch half-width in sigmas
};

// Status of one frame (the per-frame path reports, never throws).
enum class IrRasterStatus { kOk, kBadSize, kNoBackground };

// The pixel rectangle [u_begin, u_end) x [v_begin, v_end) a blob's patch covers on the frame.
struct IrPatch {
  int u_begin = 0, u_end = 0, v_begin = 0, v_end = 0;
};

// Holds the float32 work frame: sized once at construction, no allocation per frame.
// Copyable and movable (a plain value); one instance per camera thread (not thread-safe).
class IrRasterizer {
 public:
  // width, height: the frame (px), 1..4096 each (throws InvalidArgument otherwise).
  IrRasterizer(int width, int height);

  int width() const { return width_; }
  int height() const { return height_; }

  // Draws `blobs` (in order) onto `background` (width x height float32 counts, row-major) and writes
  // clip(frame, 0, saturation) truncated to uint16 into `out` (width x height, row-major). Blobs with
  // a non-finite centre or one more than 1e6 px off the frame are skipped (nothing of them lands on
  // it). Real-time: no allocation, no lock, no throw.
  IrRasterStatus Render(const float* background, std::size_t background_size, const IrBlob* blobs,
                        std::size_t n_blobs, double saturation, std::uint16_t* out, std::size_t out_size);

  // Not real time (allocates): holds `n_frames` backgrounds (back to back, each width x height float32
  // counts) and each one's clip(background, 0, saturation) as uint16, replacing any held before.
  // Throws InvalidArgument if `size` is not n_frames * width * height or n_frames is 0.
  void SetBackgrounds(const float* frames, std::size_t size, std::size_t n_frames, double saturation);
  std::size_t background_count() const { return n_backgrounds_; }

  // Render(held background `background`, blobs, the saturation given to SetBackgrounds), the same pixels
  // to the last bit: the held uint16 background is copied and only the rectangle that holds every
  // blob's patch is drawn in float32 and converted (a frame's blobs cover a small part of it).
  // kNoBackground for an index not held. Real-time: no allocation, no lock, no throw.
  IrRasterStatus RenderOn(std::size_t background, const IrBlob* blobs, std::size_t n_blobs, std::uint16_t* out,
                          std::size_t out_size);

  // The patch of `b` on this frame; false when nothing of it lands (a blob Render skips).
  bool Patch(const IrBlob& b, IrPatch* patch) const;

 private:
  void Draw(const IrBlob& b);

  int width_;
  int height_;
  std::vector<float> frame_;
  std::vector<double> gu_;    // a blob's Gaussian factor per column of its patch
  std::vector<double> du2_;   // its squared column distance per column
  std::vector<float> backgrounds_;             // SetBackgrounds' frames, back to back
  std::vector<std::uint16_t> clipped_;         // each one clipped to [0, saturation_] and truncated
  std::size_t n_backgrounds_ = 0;
  float saturation_ = 65535.0f;
};

}  // namespace arcloop
