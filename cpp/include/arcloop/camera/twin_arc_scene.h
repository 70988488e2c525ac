// The twin camera's scene geometry of one frame: where the arc's bright centre is in the camera
// frame, from the three machines' joint states through the cell's kinematics, the true hand-eye and
// the plant's true surface under the torch (arcloop/twin/cell.py, TwinCell._scene, keeps the random
// draws, the layer bookkeeping and a NumPy reference of this; tests hold them together).
//
// Frames: W world (MA2010 base), T torch TCP (tool z along the torch axis), P part, S positioner
// table, F MA1440 flange, C camera (OpenCV: z optical axis). Units: mm, rad.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "arcloop/height/height_estimator.h"
#include "arcloop/kinematics/kinematics.h"

namespace arcloop {

// The plant's true surface of the layer being welded: `samples` per segment (n_segments of them, in
// segment order, a sample j of a segment at (j + 0.5) / samples along it) along the chord polyline
// `chord_P` (n_segments + 1 points in P). A closed part's surface wraps around; an open one's is held
// at its ends.
struct TwinSurfaceView {
  const double* heights = nullptr;   // n_segments * samples flattened heights (mm)
  int n_segments = 0;
  int samples = 0;                   // per segment
  const double* chord_P = nullptr;   // n_segments + 1 points (mm, in P), x y z each, back to back
  bool closed = false;
};

// What the camera sees of the arc this frame (mm, in C).
struct TwinArcPoint {
  Eigen::Vector3d p_C = Eigen::Vector3d::Zero();        // the arc's bright centre (the TCP when no arc)
  bool has_mirror = false;
  Eigen::Vector3d p_C_mirror = Eigen::Vector3d::Zero();  // the arc mirrored about the surface (the pool)
};

class TwinArcScene {
 public:
  // model: the cell (held by reference, must outlive this); X_SP: the part on the positioner table;
  // flattening: the plan's (its flattened height is the planner's convention, h_d).
  TwinArcScene(const CellModel& model, const Eigen::Isometry3d& X_SP, const PolarFlattening& flattening);

  // The arc point of the instant. q_robot (6), q_station (2), q_camera (6): rad. X_FC: the camera on the
  // flange (the true hand-eye of this layer). arc: the arc burns over a known segment `segment`; then
  // the centre is the torch-axis point whose flattened height is (the surface under the torch, or
  // `fallback_height` when `surface` is null or the segment is not on it) + `above`, found by Newton on
  // the axis (<= 8 steps, central differences of 1e-3 mm); mirror: also the point 2 above / slope
  // further along the axis (the pool's reflection, skipped for a slope under 1e-9). No arc: the TCP.
  // Real time: no allocation, no throw (a joint vector of the wrong size gives NaNs).
  TwinArcPoint Compute(const Eigen::VectorXd& q_robot, const Eigen::VectorXd& q_station,
                       const Eigen::VectorXd& q_camera, const Eigen::Isometry3d& X_FC, bool arc, double above,
                       int segment, const TwinSurfaceView* surface, double fallback_height, bool mirror) const;

  // The true surface under the TCP p_PT (in P) along `segment` (interpolated at the TCP's projection onto
  // the segment's chord); false when it cannot be said (no surface, segment off it).
  static bool SurfaceUnder(const TwinSurfaceView& surface, int segment, const Eigen::Vector3d& p_PT, double* h);

 private:
  const CellModel& model_;
  Eigen::Isometry3d X_SP_;
  PolarFlattening flattening_;
};

}  // namespace arcloop
