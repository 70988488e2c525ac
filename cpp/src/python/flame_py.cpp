// arcloop.core: FlameTracker, CameraModel, SegmentAggregator, height geometry (flame area).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstring>
#include <limits>
#include <optional>
#include <string>

#include "arcloop/camera/camera_model.h"
#include "arcloop/flame/flame_tracker.h"
#include "arcloop/height/height_estimator.h"
#include "arcloop/height/segment_aggregator.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

namespace arcloop {
namespace {

// Wraps a 2-D uint8/uint16 numpy array as a cv::Mat without copying (rows may be strided;
// columns must be contiguous, else a contiguous copy is made and kept alive in `keep`).
cv::Mat AsMat(const py::array& frame, py::array* keep) {
  ARCLOOP_THROW_UNLESS(frame.ndim() == 2, "frame: expected a 2-D array (height, width), got ", frame.ndim(),
                       " dimensions");
  int type = -1;
  if (frame.dtype().is(py::dtype::of<std::uint16_t>())) type = CV_16UC1;
  else if (frame.dtype().is(py::dtype::of<std::uint8_t>())) type = CV_8UC1;
  ARCLOOP_THROW_UNLESS(type >= 0, "frame: expected dtype uint16 (raw counts) or uint8, got ",
                       std::string(py::str(frame.dtype())));
  ARCLOOP_THROW_UNLESS(frame.shape(0) > 0 && frame.shape(1) > 0, "frame: empty array");
  py::array a = frame;
  if (a.strides(1) != a.itemsize() || a.strides(0) < a.shape(1) * a.itemsize()) {
    a = py::array::ensure(frame, py::array::c_style);
  }
  *keep = a;
  return cv::Mat(static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), type, const_cast<void*>(a.data()),
                 static_cast<size_t>(a.strides(0)));
}

py::tuple BoxTuple(const PixelBox& b) { return py::make_tuple(b.x, b.y, b.width, b.height); }

}  // namespace
}  // namespace arcloop

ARCLOOP_PYBIND(flame) {
  using namespace arcloop;

  py::class_<FlameDetection>(m, "FlameDetection", "One flame found by FlameTracker.detect (pixels, frame units).")
      .def_readonly("u", &FlameDetection::u, "Centroid column (px; pixel centres at integers).")
      .def_readonly("v", &FlameDetection::v, "Centroid row (px).")
      .def_readonly("area", &FlameDetection::area, "Component size (px).")
      .def_readonly("mean_intensity", &FlameDetection::mean_intensity, "Mean over the component (frame units).")
      .def_readonly("peak_intensity", &FlameDetection::peak_intensity, "Brightest pixel (frame units).")
      .def_property_readonly("bbox", [](const FlameDetection& d) { return BoxTuple(d.bbox); },
                             "(x, y, width, height) of the component in pixels.")
      .def_readonly("threshold", &FlameDetection::threshold, "Pixels above this were hot (frame units).")
      .def_readonly("from_roi", &FlameDetection::from_roi, "Found by the ROI search.")
      .def_readonly("components", &FlameDetection::components, "Components that passed the area gates.")
      .def("__repr__", [](const FlameDetection& d) {
        return "FlameDetection(u=" + std::to_string(d.u) + ", v=" + std::to_string(d.v) +
               ", area=" + std::to_string(d.area) + ", mean_intensity=" + std::to_string(d.mean_intensity) + ")";
      });

  const FlameTrackerOptions defaults;
  py::class_<FlameTracker>(m, "FlameTracker",
                           "IR flame tracker (the lab's method by default: threshold max(floor, ratio*max), "
                           "4-connected components, area > 4 px, highest mean, centroid), with ROI tracking.")
      .def(py::init([](double floor_16u, double floor_8u, double ratio, int min_area, double max_area_fraction,
                       const std::string& rule, const std::string& centroid, bool roi_tracking, int roi_margin,
                       double roi_min_peak_ratio, int roi_refresh_frames, int max_width, int max_height) {
             FlameTrackerOptions o;
             o.floor_16u = floor_16u;
             o.floor_8u = floor_8u;
             o.ratio = ratio;
             o.min_area = min_area;
             o.max_area_fraction = max_area_fraction;
             o.rule = ParseFlameComponentRule(rule);
             o.centroid = ParseFlameCentroid(centroid);
             o.roi_tracking = roi_tracking;
             o.roi_margin = roi_margin;
             o.roi_min_peak_ratio = roi_min_peak_ratio;
             o.roi_refresh_frames = roi_refresh_frames;
             o.max_width = max_width;
             o.max_height = max_height;
             return FlameTracker(o);
           }),
           py::kw_only(), py::arg("floor_16u") = defaults.floor_16u, py::arg("floor_8u") = defaults.floor_8u,
           py::arg("ratio") = defaults.ratio, py::arg("min_area") = defaults.min_area,
           py::arg("max_area_fraction") = defaults.max_area_fraction,
           py::arg("rule") = ToString(defaults.rule), py::arg("centroid") = ToString(defaults.centroid),
           py::arg("roi_tracking") = defaults.roi_tracking, py::arg("roi_margin") = defaults.roi_margin,
           py::arg("roi_min_peak_ratio") = defaults.roi_min_peak_ratio,
           py::arg("roi_refresh_frames") = defaults.roi_refresh_frames, py::arg("max_width") = defaults.max_width,
           py::arg("max_height") = defaults.max_height,
           "Options as in arcloop/flame_tracker.h; rule: highest_mean | largest_area | brightest_peak | "
           "nearest_to_last; centroid: binary | intensity_weighted.")
      .def(
          "detect",
          [](FlameTracker& t, const py::array& frame) -> py::object {
            py::array keep;
            const cv::Mat mat = AsMat(frame, &keep);
            ARCLOOP_THROW_UNLESS(mat.cols <= t.options().max_width && mat.rows <= t.options().max_height,
                                 "frame: ", mat.cols, "x", mat.rows, " is larger than max_width x max_height = ",
                                 t.options().max_width, "x", t.options().max_height);
            FlameDetection d;
            FlameStatus status;
            {
              py::gil_scoped_release release;
              status = t.Detect(mat, &d);
            }
            if (status != FlameStatus::kDetected) return py::none();
            return py::cast(d);
          },
          py::arg("frame"),
          "Finds the flame in a 2-D uint16 (raw counts) or uint8 frame; None when there is none (arc off). "
          "ValueError on another dtype or shape.")
      .def("reset", &FlameTracker::Reset, "Drops the ROI lock.")
      .def_property_readonly("locked", &FlameTracker::locked)
      .def_property_readonly("stats", [](const FlameTracker& t) {
        const auto& s = t.stats();
        py::dict d;
        d["frames"] = s.frames;
        d["detections"] = s.detections;
        d["roi_searches"] = s.roi_searches;
        d["roi_fallbacks"] = s.roi_fallbacks;
        d["roi_refreshes"] = s.roi_refreshes;
        d["no_hot_pixels"] = s.no_hot_pixels;
        d["no_component"] = s.no_component;
        d["invalid_frames"] = s.invalid_frames;
        d["labels_dropped"] = s.labels_dropped;
        return d;
      });

  py::class_<CameraModel>(m, "CameraModel",
                          "Pinhole + OpenCV distortion (k1, k2, p1, p2, k3) camera; X_FC = camera in the MA1440 "
                          "flange frame (4x4, mm).")
      .def(py::init([](double fx, double fy, double cx, double cy, const std::vector<double>& distortion, int width,
                       int height, const Eigen::Matrix4d& X_FC) {
             ARCLOOP_THROW_UNLESS(distortion.size() == 5, "distortion: expected 5 values (k1, k2, p1, p2, k3), got ",
                                  distortion.size());
             Eigen::Isometry3d X(X_FC);
             return CameraModel(CameraIntrinsics{fx, fy, cx, cy},
                                CameraDistortion{distortion[0], distortion[1], distortion[2], distortion[3],
                                                 distortion[4]},
                                width, height, X);
           }),
           py::kw_only(), py::arg("fx"), py::arg("fy"), py::arg("cx"), py::arg("cy"),
           py::arg("distortion") = std::vector<double>(5, 0.0), py::arg("width"), py::arg("height"),
           py::arg("X_FC") = Eigen::Matrix4d::Identity())
      .def_property_readonly("width", &CameraModel::width)
      .def_property_readonly("height", &CameraModel::height)
      .def_property_readonly("X_FC", [](const CameraModel& c) { return Eigen::Matrix4d(c.X_FC().matrix()); })
      .def(
          "pixel_to_ray",
          [](const CameraModel& c, double u, double v) -> py::object {
            Eigen::Vector3d ray;
            if (!c.PixelToRay(Eigen::Vector2d(u, v), &ray)) return py::none();
            return py::cast(ray);
          },
          py::arg("u"), py::arg("v"), "Unit ray in the camera frame, or None outside the model's valid field.")
      .def(
          "project",
          [](const CameraModel& c, const Eigen::Vector3d& p_CP_C) -> py::object {
            Eigen::Vector2d uv;
            if (!c.Project(p_CP_C, &uv)) return py::none();
            return py::cast(uv);
          },
          py::arg("p_CP_C"), "Pixel (u, v) of a point in the camera frame (mm), None behind the camera.")
      .def(
          "project_points",
          [](const CameraModel& c, const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>& p_C) {
            Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> uv(p_C.rows(), 2);
            for (Eigen::Index i = 0; i < p_C.rows(); ++i) {
              Eigen::Vector2d q;
              if (c.Project(p_C.row(i).transpose(), &q)) uv.row(i) = q.transpose();
              else uv.row(i).setConstant(std::numeric_limits<double>::quiet_NaN());
            }
            return uv;
          },
          py::arg("p_C"), "Pixels (N x 2) of points (N x 3, camera frame, mm); NaN rows for points behind the camera. "
          "For renderers.")
      .def(
          "project_world",
          [](const CameraModel& c, const Eigen::Matrix4d& X_WC, const Eigen::Vector3d& p_WP) -> py::object {
            Eigen::Vector2d uv;
            if (!c.ProjectOpenCV(Eigen::Isometry3d(X_WC), p_WP, &uv)) return py::none();
            return py::cast(uv);
          },
          py::arg("X_WC"), py::arg("p_WP"), "Pixel of a world point seen from X_WC (cv::projectPoints).");

  py::class_<SegmentHeight>(m, "SegmentHeight", "Robust per-segment height (mm); missing -> height NaN.")
      .def_readonly("segment", &SegmentHeight::segment)
      .def_readonly("height", &SegmentHeight::height)
      .def_readonly("median", &SegmentHeight::median)
      .def_readonly("spread", &SegmentHeight::spread)
      .def_readonly("count", &SegmentHeight::count)
      .def_readonly("rejected", &SegmentHeight::rejected)
      .def_readonly("poor", &SegmentHeight::poor)
      .def_readonly("total", &SegmentHeight::total)
      .def_readonly("missing", &SegmentHeight::missing);

  py::class_<AggregateSummary>(m, "AggregateSummary",
                               "The layer's quality gate: gate = max(max_quality, median + quality_excess) (mm).")
      .def_readonly("quality_median_mm", &AggregateSummary::quality_median_mm)
      .def_readonly("quality_gate_mm", &AggregateSummary::quality_gate_mm)
      .def_readonly("observations", &AggregateSummary::observations)
      .def_readonly("poor", &AggregateSummary::poor);

  const SegmentAggregatorOptions agg_defaults;
  py::class_<SegmentAggregator>(m, "SegmentAggregator",
                                "Per-segment robust mean: drop quality > max(max_quality, layer median quality + "
                                "quality_excess), then median, MAD scale, keep |h - median| <= reject_k scaled "
                                "MADs; fewer than min_count kept -> missing.")
      .def(py::init([](int n_segments, int min_count, double reject_k, double min_scale, double max_quality,
                       double quality_excess, int max_per_segment) {
             SegmentAggregatorOptions o;
             o.min_count = min_count;
             o.reject_k = reject_k;
             o.min_scale = min_scale;
             o.max_quality = max_quality;
             o.quality_excess = quality_excess;
             o.max_per_segment = max_per_segment;
             return SegmentAggregator(n_segments, o);
           }),
           py::arg("n_segments"), py::kw_only(), py::arg("min_count") = agg_defaults.min_count,
           py::arg("reject_k") = agg_defaults.reject_k, py::arg("min_scale") = agg_defaults.min_scale,
           py::arg("max_quality") = agg_defaults.max_quality,
           py::arg("quality_excess") = agg_defaults.quality_excess,
           py::arg("max_per_segment") = agg_defaults.max_per_segment)
      .def("add", &SegmentAggregator::Add, py::arg("segment"), py::arg("height"), py::arg("quality") = 0.0)
      .def(
          "add_many",
          [](SegmentAggregator& a, const py::array_t<int, py::array::c_style | py::array::forcecast>& segment,
             const py::array_t<double, py::array::c_style | py::array::forcecast>& height,
             const std::optional<py::array_t<double, py::array::c_style | py::array::forcecast>>& quality) {
            ARCLOOP_THROW_UNLESS(segment.ndim() == 1 && height.ndim() == 1 && segment.size() == height.size(),
                                 "add_many: expected two 1-D arrays of equal length");
            ARCLOOP_THROW_UNLESS(!quality || (quality->ndim() == 1 && quality->size() == height.size()),
                                 "add_many: quality must be a 1-D array as long as height");
            int accepted = 0;
            for (py::ssize_t i = 0; i < segment.size(); ++i)
              accepted += a.Add(segment.at(i), height.at(i), quality ? quality->at(i) : 0.0);
            return accepted;
          },
          py::arg("segment"), py::arg("height"), py::arg("quality") = py::none(),
          "Adds many observations (quality in mm, 0 when not given); returns how many were stored.")
      .def("finish", [](const SegmentAggregator& a) { return a.Finish(); },
           "One SegmentHeight per segment, in segment order.")
      .def("summary", &SegmentAggregator::Summary,
           "The layer's quality median and gate (mm), as finish() applies them.")
      .def("reset", &SegmentAggregator::Reset)
      .def_property_readonly("n_segments", &SegmentAggregator::n_segments);

  m.def(
      "polar_flattened_height",
      [](const Eigen::Ref<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>>& p_P,
         const Eigen::Vector3d& axis_point, const Eigen::Vector3d& axis_dir, double theta, double base_thickness) {
        ARCLOOP_THROW_UNLESS(axis_dir.norm() > 1e-9, "axis_dir must not be zero");
        PolarFlattening f;
        f.p_PR_P = axis_point;
        f.axis_P = axis_dir;
        f.theta = theta;
        f.base_thickness = base_thickness;
        Eigen::VectorXd h(p_P.rows());
        for (Eigen::Index i = 0; i < p_P.rows(); ++i) h[i] = f.Height(p_P.row(i).transpose());
        return h;
      },
      py::arg("p_P"), py::arg("axis_point"), py::arg("axis_dir"), py::arg("theta"), py::arg("base_thickness"),
      "The daemon's flattened heights (mm) of part-frame points (N, 3): PolarFlattening, the planner's convention.");

  m.def(
      "estimate_height",
      [](const CameraModel& camera, double u, double v, const Eigen::Matrix4d& X_WT, const Eigen::Matrix4d& X_WC,
         const Eigen::Matrix4d& X_WP, const Eigen::Vector3d& p_PR_P, const Eigen::Vector3d& axis_P, double angle,
         double base_thickness, double height_offset) {
        HeightEstimatorOptions o;
        o.base_thickness = base_thickness;
        o.height_offset = height_offset;
        LayerFlattening layer{p_PR_P, axis_P, angle};
        HeightObservation obs;
        HeightEstimator::Estimate(camera, o, Eigen::Vector2d(u, v), Eigen::Isometry3d(X_WT), Eigen::Isometry3d(X_WC),
                                  Eigen::Isometry3d(X_WP), layer, &obs);
        py::dict d;
        d["status"] = ToString(obs.status);
        d["height"] = obs.height;
        d["ray_axis_distance"] = obs.ray_axis_distance;
        // The keys predate the frame letters of docs/frames.md (flame point M): kept for Python.
        d["p_WF"] = obs.p_WM;
        d["p_PF_P"] = obs.p_PM_P;
        return d;
      },
      py::arg("camera"), py::arg("u"), py::arg("v"), py::arg("X_WT"), py::arg("X_WC"), py::arg("X_WP"),
      py::kw_only(), py::arg("p_PR_P") = Eigen::Vector3d::Zero(), py::arg("axis_P") = Eigen::Vector3d::UnitY(),
      py::arg("angle") = 0.0, py::arg("base_thickness") = 4.0, py::arg("height_offset") = 0.0,
      "Height of one observation from explicit 4x4 poses (mm, rad): dict with status, height, ray_axis_distance.");
}
