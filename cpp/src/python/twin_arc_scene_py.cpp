// arcloop.core.TwinArcScene: the twin camera's per-frame geometry (arcloop/camera/twin_arc_scene.h).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>

#include "arcloop/camera/twin_arc_scene.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

namespace {

Eigen::Isometry3d Pose(const Eigen::Matrix4d& M) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = M.topLeftCorner<3, 3>();
  X.translation() = M.topRightCorner<3, 1>();
  return X;
}

using Doubles = py::array_t<double, py::array::c_style | py::array::forcecast>;

}  // namespace

ARCLOOP_PYBIND(twin_arc_scene) {
  using arcloop::CellModel;
  using arcloop::TwinArcScene;
  py::class_<TwinArcScene>(m, "TwinArcScene",
                           "The twin camera's arc point per frame: the joint states through the cell's kinematics, "
                           "the true hand-eye and the plant's true surface (TwinCell._scene's geometry).")
      .def(py::init([](const CellModel& model, const Eigen::Matrix4d& X_SP, const Eigen::Vector3d& axis_point,
                       const Eigen::Vector3d& axis_dir, double theta, double base_thickness) {
             for (auto mach : {arcloop::Machine::kMA2010, arcloop::Machine::kMA1440, arcloop::Machine::kD500B})
               ARCLOOP_THROW_UNLESS(model.has(mach), "TwinArcScene: the cell model lacks machine ",
                                    static_cast<int>(mach), " (it needs the MA2010, MA1440 and D500B)");
             ARCLOOP_THROW_UNLESS(axis_dir.norm() > 1e-9, "TwinArcScene: axis_dir must not be zero");
             arcloop::PolarFlattening f;
             f.p_PR_P = axis_point;
             f.axis_P = axis_dir;
             f.theta = theta;
             f.base_thickness = base_thickness;
             return TwinArcScene(model, Pose(X_SP), f);
           }),
           py::arg("model"), py::arg("X_SP"), py::arg("axis_point"), py::arg("axis_dir"), py::arg("theta"),
           py::arg("base_thickness"), py::keep_alive<1, 2>(),
           "model: core.CellModel (kept alive); X_SP: the part on the positioner table (4x4, mm); the plan's "
           "flattening (axis point and direction in P (mm), layer angle (rad), base thickness (mm)).")
      .def(
          "compute",
          [](const TwinArcScene& scene, const Eigen::VectorXd& q_robot, const Eigen::VectorXd& q_station,
             const Eigen::VectorXd& q_camera, const Eigen::Matrix4d& X_FC, bool arc, double above, int segment,
             py::object surface, py::object chord, bool closed, double fallback_height, bool mirror) {
            arcloop::TwinSurfaceView view;
            Doubles heights, points;
            const bool with_surface = !surface.is_none() && !chord.is_none();
            if (with_surface) {
              heights = Doubles::ensure(surface);
              points = Doubles::ensure(chord);
              if (!heights || heights.ndim() != 1 || !points || points.ndim() != 2 || points.shape(1) != 3 ||
                  points.shape(0) < 2)
                throw arcloop::InvalidArgument("TwinArcScene.compute: surface (M,) and chord (N + 1, 3) expected");
              view.n_segments = static_cast<int>(points.shape(0) - 1);
              view.samples = static_cast<int>(heights.shape(0) / view.n_segments);
              if (view.samples < 1)
                throw arcloop::InvalidArgument("TwinArcScene.compute: " + std::to_string(heights.shape(0)) +
                                               " surface samples for " + std::to_string(view.n_segments) +
                                               " segments");
              view.heights = heights.data();
              view.chord_P = points.data();
              view.closed = closed;
            }
            const arcloop::TwinArcPoint p = scene.Compute(q_robot, q_station, q_camera, Pose(X_FC), arc, above,
                                                          segment, with_surface ? &view : nullptr,
                                                          fallback_height, mirror);
            py::object m_C = py::none();
            if (p.has_mirror) m_C = py::cast(Eigen::Vector3d(p.p_C_mirror));
            return py::make_tuple(Eigen::Vector3d(p.p_C), m_C);
          },
          py::arg("q_robot"), py::arg("q_station"), py::arg("q_camera"), py::arg("X_FC"), py::arg("arc"),
          py::arg("above"), py::arg("segment"), py::arg("surface"), py::arg("chord"), py::arg("closed"),
          py::arg("fallback_height"), py::arg("mirror"),
          "(p_C, p_C_mirror or None): the arc's bright centre in the camera frame (mm; the TCP when not arc) and "
          "its mirror about the surface when asked. surface: the "
          "layer's true heights (M,) over chord (N + 1, 3) points in P, or None (then fallback_height).");
}
