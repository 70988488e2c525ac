#pragma once
// Frame letters and notation (X_AB, p_AB_C): docs/frames.md.
// Kinematics of the cell: the MA2010 welding robot with its torch, the MA1440 camera robot
// with its camera, and the D500B 2-axis positioner, loaded from one URDF (urdf/cell.urdf)
// with urdfdom into KDL chains (the KDL tree is built here; no kdl_parser).
//
// Frames (Drake-style names):
//   W  world = the MA2010 base frame (docs/process.md, kinematics places every machine in it)
//   B  a machine's base frame (link `<prefix>_base_link`)
//   F  a machine's flange (ToolFrame::kFlange): the robot flange (Yaskawa convention: z out of the
//      flange, x down at the zero pose); for the D500B the turntable joint frame
//   T  the torch TCP on the MA2010 flange (z = torch axis, pointing from the torch to the work)
//   C  the camera optical frame on the MA1440 flange (z = optical axis, x right, y down in the image);
//      the URDF's X_FC is a hand-eye placeholder: a calibrated one composes as X_WC = X_WF(q) * X_FC
//      (ForwardKinematics(..., ToolFrame::kFlange) times the camera config's transform)
//   S  the positioner table TCP (D500B, 50 mm above the turntable joint); the part frame is fixed to S
// Units: positions in mm, angles and joint values in rad, joint velocities in rad/s; DX200
// pulses only through JointsToPulses / PulsesToJoints (pulses-per-degree table in kinematics.cpp,
// overridable per cell through CellModel::Options).
//
// Pattern (Pinocchio): an immutable CellModel (copyable, shares its data) and free functions.
// ForwardKinematics allocates nothing and may run on the per-frame path; the IK functions
// are for planning (they allocate) and report a status, never throw on an unreachable pose.
#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <memory>
#include <string>
#include <vector>

namespace arcloop {

/// The machines of the cell; the numbers index arrays in the bindings.
enum class Machine { kMA2010 = 0, kMA1440 = 1, kD500B = 2 };

/// Which frame of a machine ForwardKinematics returns.
enum class ToolFrame {
  kFlange = 0,  ///< robot flange F (for the D500B: the turntable joint frame)
  kTool = 1,    ///< torch TCP T (MA2010), camera C (MA1440), table TCP S (D500B)
};

/// "ma2010", "ma1440", "d500b": the link/joint name prefix in the URDF.
const char* MachineName(Machine m);

/// Joint limits of one machine, from the URDF (continuous joints: +-infinity).
struct JointLimits {
  Eigen::VectorXd lower;     ///< rad
  Eigen::VectorXd upper;     ///< rad
  Eigen::VectorXd velocity;  ///< rad/s
};

/// The cell as loaded from a URDF. Immutable; copies share the same data.
class CellModel {
 public:
  struct Options {
    /// Pulses per degree per joint, by machine; empty = the DX200 table of docs/process.md
    /// section 4 (DefaultPulsesPerDegree).
    std::array<Eigen::VectorXd, 3> pulses_per_degree;
  };

  CellModel(const CellModel&) = default;
  CellModel& operator=(const CellModel&) = default;
  CellModel(CellModel&&) = default;
  CellModel& operator=(CellModel&&) = default;

  /// Loads a URDF file. The cell URDF holds all three machines; a single-machine URDF
  /// (urdf/ma2010.urdf ...) loads too, with only that machine present. Throws
  /// InvalidArgument naming the file and the link/joint that is missing or malformed.
  static CellModel FromUrdfFile(const std::string& path, const Options& options = {});
  /// Same from URDF text; `source` names it in error messages.
  static CellModel FromUrdfString(const std::string& xml, const std::string& source = "<urdf>",
                                  const Options& options = {});

  /// Whether the URDF holds this machine (links `<prefix>_base_link` .. its tool link).
  bool has(Machine m) const;
  /// Number of joints (6 for the robots, 2 for the positioner). Throws if absent.
  int num_joints(Machine m) const;
  /// URDF joint names in chain order.
  const std::vector<std::string>& joint_names(Machine m) const;
  const JointLimits& limits(Machine m) const;
  /// Pulses per degree per joint (DX200 encoder scale).
  const Eigen::VectorXd& pulses_per_degree(Machine m) const;
  /// Pose of the machine's base B in the world W (identity when the URDF has no world link).
  const Eigen::Isometry3d& X_WB(Machine m) const;
  /// Fixed pose of the tool frame in the flange frame F: X_FT (MA2010), X_FC (MA1440), X_FS (D500B).
  const Eigen::Isometry3d& X_FTool(Machine m) const;
  /// The file or source the model came from.
  const std::string& source() const;

  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  explicit CellModel(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<const Impl> impl_;
};

/// The DX200 pulses-per-degree table of docs/process.md, kinematics (MA2010, MA1440, D500B).
Eigen::VectorXd DefaultPulsesPerDegree(Machine m);

/// Pose of the machine's `frame` in the world, X_W<frame>(q), positions in mm.
/// `q` in rad, size num_joints(m) (checked: throws InvalidArgument). Allocates nothing.
Eigen::Isometry3d ForwardKinematics(const CellModel& model, Machine m, const Eigen::VectorXd& q,
                                    ToolFrame frame = ToolFrame::kTool);
/// Same in the machine's base frame, X_B<frame>(q).
Eigen::Isometry3d ForwardKinematicsInBase(const CellModel& model, Machine m, const Eigen::VectorXd& q,
                                          ToolFrame frame = ToolFrame::kTool);

/// Whether every joint is within [lower - tol, upper + tol] (rad).
bool WithinLimits(const CellModel& model, Machine m, const Eigen::VectorXd& q, double tol = 1e-9);

/// Integer DX200 pulses (round to nearest) of joint values in rad, and back.
Eigen::VectorXi JointsToPulses(const CellModel& model, Machine m, const Eigen::VectorXd& q);
Eigen::VectorXd PulsesToJoints(const CellModel& model, Machine m, const Eigen::VectorXi& pulses);

// ---- inverse kinematics ---------------------------------------------------------------

enum class IkStatus {
  kSolved = 0,          ///< pose reached within tolerance, joints within limits
  kOutsideLimits = 1,   ///< pose reached, but only with a joint outside its limits (q holds it)
  kNotConverged = 2,    ///< no retry reached the pose (q holds the best attempt)
  kInvalidInput = 3,    ///< wrong sizes or non-finite input
};
const char* IkStatusName(IkStatus s);

struct IkOptions {
  double position_tolerance_mm = 1e-7;     ///< |p error| accepted
  double rotation_tolerance_rad = 1e-9;    ///< |rotation error| (angle) accepted
  int max_iterations = 200;                ///< per attempt
  int max_retries = 12;                    ///< extra attempts from perturbed seeds (deterministic)
  double retry_perturbation_rad = 0.6;     ///< size of the seed perturbation of a retry
};

struct IkInfo {
  IkStatus status = IkStatus::kInvalidInput;
  int attempts = 0;             ///< seeds tried (1 = the given seed worked)
  int iterations = 0;           ///< solver iterations of the returned attempt
  double position_error_mm = 0;
  double rotation_error_rad = 0;
};

struct IkResult {
  Eigen::VectorXd q;  ///< rad; joint angles wrapped by 2*pi towards the seed and into the limits
  IkInfo info;
  bool ok() const { return info.status == IkStatus::kSolved; }
};

/// Robot IK: joints placing `frame` (default the tool: torch TCP for the MA2010, camera for the
/// MA1440) at the world pose `X_W_target` (mm), seeded from `q_seed` (rad; use the previous point).
/// KDL's Levenberg-Marquardt solver, then 2*pi wrapping into the URDF limits, with retries from
/// perturbed seeds when it fails or lands outside the limits.
IkResult InverseKinematics(const CellModel& model, Machine m, const Eigen::Isometry3d& X_W_target,
                           const Eigen::VectorXd& q_seed, const IkOptions& options = {},
                           ToolFrame frame = ToolFrame::kTool);

/// Positioner IK: D500B joints (tilt, turntable) that turn the part so the direction `n_S`
/// (a unit vector in the table frame S, e.g. the current layer's growth normal) points straight
/// up in the world (+z_W, against gravity), i.e. the deposition direction is along gravity.
/// Closed form (two solutions, or a free turntable when n_S is along its axis); returns the one
/// within limits nearest to `q_seed` (turntable angle wrapped by 2*pi towards the seed).
/// `info.rotation_error_rad` is the angle between R_WS(q) n_S and +z_W.
IkResult PositionerIk(const CellModel& model, const Eigen::Vector3d& n_S, const Eigen::Vector2d& q_seed);

/// A camera pose X_WC looking at the world point `p_W_target` (mm) from `distance_mm` away,
/// its optical axis z_C pitched `depression_rad` below the horizontal, seen from the horizontal
/// direction `azimuth_rad` (angle about +z_W of the line from the target to the camera); the image
/// x axis is horizontal (y_C points down-ish). For placing the MA1440 camera ("~500 mm from the
/// torch, looking 15 deg down", docs/process.md, camera) with InverseKinematics(..., kMA1440, ...).
Eigen::Isometry3d CameraViewPose(const Eigen::Vector3d& p_W_target, double distance_mm, double depression_rad,
                                 double azimuth_rad);

}  // namespace arcloop
