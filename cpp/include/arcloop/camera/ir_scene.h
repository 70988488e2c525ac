// The twin IR camera's per-frame decisions: from the frame's random uniforms and where the arc
// projects, whether the arc is visible, whether the frame is delivered, which held background it
// lies on, and the blobs it shows (the part glow, the bead trail the caller gives, the pool's
// reflection, the arc's core and halo, spatter), in drawing order. IrRasterizer then draws them.
// arcloop/twin/renderer.py (Renderer.render with backend "python") is the reference, the same
// arithmetic on the same uniforms, so the two decide the same frame to the last bit.
//
// The uniforms (kIrSceneUniforms values in [0, 1), one NumPy rng.random() call per frame) have fixed
// roles, so a frame's draws do not depend on which effects are on:
//   0 background index   1 arc visible        2, 3 flicker (Box-Muller normal)   4 saturated flash
//   5 reflection flicker  6 spatter count (Poisson by inversion, capped at kIrSceneMaxSpatter)
//   7 delivered (not a dropout)   8 + 4k .. 11 + 4k  spatter droplet k: radius, angle, size, brightness
//
// Units: pixels (u = column, v = row), raw counts; no frames: the caller projects.
#pragma once

#include <cstddef>

#include <Eigen/Core>

#include "arcloop/camera/ir_rasterizer.h"

namespace arcloop {

inline constexpr std::size_t kIrSceneMaxSpatter = 16;    ///< droplets per frame at most (P(more) < 1e-5 at 4)
inline constexpr std::size_t kIrSceneUniforms = 8 + 4 * kIrSceneMaxSpatter;
inline constexpr std::size_t kIrSceneMaxOwnBlobs = 3 + kIrSceneMaxSpatter;  ///< glow, reflection, core, spatter

/// The renderer's scene parameters (RendererConfig's, same names and units).
struct IrSceneConfig {
  double core_peak_counts = 22000.0;       ///< core peak above background (counts)
  double core_sigma_u_px = 2.2;            ///< core width (px)
  double core_sigma_v_px = 3.0;            ///< core height (px)
  double halo_counts = 2500.0;             ///< halo amplitude (counts)
  double halo_radius_px = 5.0;             ///< halo scale (px)
  double peak_jitter = 0.08;               ///< relative flicker of the core
  double part_glow_counts = 600.0;         ///< part glow at hotness 1 (counts)
  double spatter_per_frame = 0.8;          ///< mean droplets per visible-arc frame
  double spatter_radius_px = 35.0;         ///< droplet spread (px)
  double dropout_probability = 0.01;       ///< a frame not delivered
  double arc_invisible_probability = 0.01; ///< an arc-on frame without a visible arc
  double saturation_counts = 65535.0;      ///< the sensor's range (counts)
  double reflection_fraction = 0.0;        ///< the pool's mirror image: its peak / the arc's (0: none)
  double saturation_probability = 0.0;     ///< an arc-on frame whose core saturates
  double saturation_gain = 3.0;            ///< such a core's peak / the sensor's range
};

/// Where the scene is on the sensor this frame.
struct IrSceneInput {
  Eigen::Vector2d arc_uv{0.0, 0.0};     ///< the arc point's projection (px); non-finite: not on the sensor
  Eigen::Vector2d mirror_uv{0.0, 0.0};  ///< its mirror about the surface (px); non-finite: none
  double hotness = 1.0;                 ///< the part's hotness (1: a layer's usual heat)
  bool arc_on = false;                  ///< the controller's arc is on
};

struct IrSceneDecision {
  std::size_t background = 0;  ///< the held background frame the blobs go on
  bool visible = false;        ///< the arc is drawn (FLAG_ARC_VISIBLE)
  bool delivered = true;       ///< false: a dropout (the camera does not deliver this frame)
  std::size_t n_blobs = 0;     ///< blobs written (trail included)
};

/// Decides one frame. `uniforms`: kIrSceneUniforms values in [0, 1); `trail`: the bead trail's blobs
/// (drawn after the glow); `out`: room for `capacity` blobs (n_trail + kIrSceneMaxOwnBlobs is always
/// enough; blobs beyond `capacity` are left out). Real-time: no allocation, no lock, no throw.
IrSceneDecision DecideIrScene(const IrSceneConfig& config, const IrSceneInput& input, const double* uniforms,
                              std::size_t n_backgrounds, const IrBlob* trail, std::size_t n_trail, IrBlob* out,
                              std::size_t capacity);

/// Poisson(mean) by inversion of uniform `u` in [0, 1), at most `cap` (the reference's loop).
std::size_t PoissonByInversion(double mean, double u, std::size_t cap);

}  // namespace arcloop
