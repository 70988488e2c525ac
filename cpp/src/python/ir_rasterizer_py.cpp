// arcloop.core.IrRasterizer: the twin renderer's fast path (arcloop/camera/ir_rasterizer.h).
// NumPy in and out: a float32 background frame and an (N, 8) float64 blob table in, a uint16 frame out.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "arcloop/camera/frame_message.h"
#include "arcloop/camera/ir_rasterizer.h"
#include "arcloop/camera/ir_scene.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

namespace {

constexpr std::size_t kStackBlobs = 64;

// The (N, 8) blob table as IrBlobs: into `stack` when it fits (the per-frame path), else into `heap`.
const arcloop::IrBlob* BlobTable(const py::array_t<double, py::array::c_style | py::array::forcecast>& blobs,
                                 arcloop::IrBlob* stack, std::vector<arcloop::IrBlob>* heap, std::size_t* n_out) {
  if (!(blobs.ndim() == 2 && blobs.shape(1) == 8) && !(blobs.ndim() == 1 && blobs.shape(0) == 0))
    throw arcloop::InvalidArgument(
        "blobs: expected an (N, 8) table (u0, v0, amp, sigma_u, sigma_v, halo, halo_radius, reach)");
  const auto n = static_cast<std::size_t>(blobs.ndim() == 2 ? blobs.shape(0) : 0);
  arcloop::IrBlob* table = stack;
  if (n > kStackBlobs) {
    heap->resize(n);
    table = heap->data();
  }
  const double* b = blobs.data();
  for (std::size_t k = 0; k < n; ++k)
    table[k] = arcloop::IrBlob{b[8 * k], b[8 * k + 1], b[8 * k + 2], b[8 * k + 3],
                               b[8 * k + 4], b[8 * k + 5], b[8 * k + 6], b[8 * k + 7]};
  *n_out = n;
  return table;
}

// The IrSceneConfig field of each keyword (RendererConfig's names).
const std::vector<std::pair<const char*, double arcloop::IrSceneConfig::*>>& SceneFields() {
  using C = arcloop::IrSceneConfig;
  static const std::vector<std::pair<const char*, double C::*>> fields = {
      {"core_peak_counts", &C::core_peak_counts}, {"core_sigma_u_px", &C::core_sigma_u_px},
      {"core_sigma_v_px", &C::core_sigma_v_px}, {"halo_counts", &C::halo_counts},
      {"halo_radius_px", &C::halo_radius_px}, {"peak_jitter", &C::peak_jitter},
      {"part_glow_counts", &C::part_glow_counts}, {"spatter_per_frame", &C::spatter_per_frame},
      {"spatter_radius_px", &C::spatter_radius_px}, {"dropout_probability", &C::dropout_probability},
      {"arc_invisible_probability", &C::arc_invisible_probability}, {"saturation_counts", &C::saturation_counts},
      {"reflection_fraction", &C::reflection_fraction}, {"saturation_probability", &C::saturation_probability},
      {"saturation_gain", &C::saturation_gain}};
  return fields;
}

// float64, C-contiguous (converted if not): an (N, 8) blob table, a (kIrSceneUniforms,) uniform vector
using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

const double* Uniforms(const DoubleArray& uniforms) {
  if (uniforms.ndim() != 1 || static_cast<std::size_t>(uniforms.shape(0)) != arcloop::kIrSceneUniforms)
    throw arcloop::InvalidArgument("uniforms: expected " + std::to_string(arcloop::kIrSceneUniforms) +
                                   " values in [0, 1) (core.IR_SCENE_UNIFORMS)");
  return uniforms.data();
}

// A fresh camera-frame message of the rasterizer's size with its header written; *pixels: where the
// uint16 pixels go (after the 40-byte header: 2-byte aligned in a bytes object's buffer). A fresh bytes
// object is mutable until it is shared (the CPython idiom for building bytes).
py::bytes NewFrameMessage(const arcloop::IrRasterizer& r, int flags, std::int64_t timestamp_ns,
                          std::uint64_t frame_index, std::int32_t job_line, std::int32_t layer,
                          std::uint16_t** pixels) {
  const std::size_t n = static_cast<std::size_t>(r.width()) * static_cast<std::size_t>(r.height());
  const std::size_t size = arcloop::kFrameHeaderSize + 2 * n;
  py::bytes out = py::reinterpret_steal<py::bytes>(PyBytes_FromStringAndSize(nullptr, static_cast<py::ssize_t>(size)));
  if (!out) throw py::error_already_set();
  char* p = PyBytes_AS_STRING(out.ptr());
  arcloop::FrameHeader h;
  h.width = static_cast<std::uint16_t>(r.width());
  h.height = static_cast<std::uint16_t>(r.height());
  h.dtype = arcloop::kFrameDtypeUint16;
  h.flags = static_cast<std::uint8_t>(flags & 0xFF);
  h.timestamp_ns = timestamp_ns;
  h.frame_index = frame_index;
  h.job_line = job_line;
  h.layer = layer;
  arcloop::WriteFrameHeader(h, p);
  *pixels = reinterpret_cast<std::uint16_t*>(p + arcloop::kFrameHeaderSize);
  return out;
}

arcloop::IrSceneInput SceneInput(double u, double v, double mirror_u, double mirror_v, double hotness, bool arc_on) {
  arcloop::IrSceneInput in;
  in.arc_uv = Eigen::Vector2d(u, v);
  in.mirror_uv = Eigen::Vector2d(mirror_u, mirror_v);
  in.hotness = hotness;
  in.arc_on = arc_on;
  return in;
}

}  // namespace

ARCLOOP_PYBIND(ir_rasterizer) {
  using arcloop::IrBlob;
  using arcloop::IrRasterizer;
  py::class_<IrRasterizer>(m, "IrRasterizer",
                           "Draws an IR scene's blobs onto a background frame (float32 counts) and converts it "
                           "to uint16 raw counts, as arcloop.twin.renderer's NumPy reference does.")
      .def(py::init<int, int>(), py::arg("width"), py::arg("height"))
      .def_property_readonly("width", &IrRasterizer::width)
      .def_property_readonly("height", &IrRasterizer::height)
      .def(
          "render",
          [](IrRasterizer& r, py::array_t<float, py::array::c_style | py::array::forcecast> background,
             py::array_t<double, py::array::c_style | py::array::forcecast> blobs, double saturation) {
            if (background.ndim() != 2 || background.shape(0) != r.height() || background.shape(1) != r.width())
              throw arcloop::InvalidArgument("background: expected a (" + std::to_string(r.height()) + ", " +
                                             std::to_string(r.width()) + ") float32 frame");
            arcloop::IrBlob stack[kStackBlobs];
            std::vector<IrBlob> heap;
            std::size_t n = 0;
            const IrBlob* table = BlobTable(blobs, stack, &heap, &n);
            py::array_t<std::uint16_t> out({r.height(), r.width()});
            {
              py::gil_scoped_release release;   // the camera thread lets the emulator's threads run
              r.Render(background.data(), static_cast<std::size_t>(background.size()), table, n,
                       saturation, out.mutable_data(), static_cast<std::size_t>(out.size()));
            }
            return out;
          },
          py::arg("background"), py::arg("blobs"), py::arg("saturation") = 65535.0,
          "The frame (height, width) uint16: background + the blobs in order, clipped to [0, saturation] and "
          "truncated. blobs: (N, 8) rows u0, v0 (px), amp (counts), sigma_u, sigma_v (px), halo (counts), "
          "halo_radius (px), reach (sigmas). ValueError on wrong shapes.")
      .def(
          "set_backgrounds",
          [](IrRasterizer& r, py::array_t<float, py::array::c_style | py::array::forcecast> frames, double saturation) {
            if (frames.ndim() != 3 || frames.shape(1) != r.height() || frames.shape(2) != r.width() ||
                frames.shape(0) < 1)
              throw arcloop::InvalidArgument("backgrounds: expected an (N, " + std::to_string(r.height()) + ", " +
                                             std::to_string(r.width()) + ") float32 stack, N >= 1");
            r.SetBackgrounds(frames.data(), static_cast<std::size_t>(frames.size()),
                             static_cast<std::size_t>(frames.shape(0)), saturation);
          },
          py::arg("frames"), py::arg("saturation") = 65535.0,
          "Holds the background frames (N, height, width) float32 counts for render_message, each also clipped "
          "to [0, saturation] (counts). ValueError on wrong shapes or a saturation outside (0, 65535].")
      .def_property_readonly("background_count", &IrRasterizer::background_count)
      .def(
          "render_message",
          [](IrRasterizer& r, std::size_t background, py::array_t<double, py::array::c_style | py::array::forcecast> blobs,
             std::int64_t timestamp_ns, std::uint64_t frame_index, std::int32_t job_line, std::int32_t layer,
             int flags) {
            arcloop::IrBlob stack[kStackBlobs];
            std::vector<IrBlob> heap;
            std::size_t n = 0;
            const IrBlob* table = BlobTable(blobs, stack, &heap, &n);
            std::uint16_t* px = nullptr;
            py::bytes out = NewFrameMessage(r, flags, timestamp_ns, frame_index, job_line, layer, &px);
            const std::size_t pixels = static_cast<std::size_t>(r.width()) * static_cast<std::size_t>(r.height());
            if (r.RenderOn(background, table, n, px, pixels) != arcloop::IrRasterStatus::kOk)
              throw arcloop::InvalidArgument("background " + std::to_string(background) + ": " +
                                             std::to_string(r.background_count()) + " held (set_backgrounds)");
            return out;
          },
          py::arg("background"), py::arg("blobs"), py::arg("timestamp_ns"), py::arg("frame_index"),
          py::arg("job_line") = -1, py::arg("layer") = -1, py::arg("flags") = 0,
          "The camera-frame message (bytes, arcloop/camera/frame_message.h) of held background `background` plus "
          "the blobs (as render), clipped to the saturation given to set_backgrounds; the same pixels as render. "
          "ValueError on a background not held or a bad blob table.")
      .def(
          "render_scene",
          [](IrRasterizer& r, const arcloop::IrSceneConfig& scene, const DoubleArray& uniforms, double u, double v,
             double mirror_u, double mirror_v, double hotness, bool arc_on, const DoubleArray& trail,
             std::int64_t timestamp_ns, std::uint64_t frame_index, std::int32_t job_line, std::int32_t layer) {
            const double* uni = Uniforms(uniforms);
            if (r.background_count() == 0)
              throw arcloop::InvalidArgument("render_scene: no backgrounds held (set_backgrounds)");
            arcloop::IrBlob trail_stack[kStackBlobs];
            std::vector<IrBlob> trail_heap;
            std::size_t n_trail = 0;
            const IrBlob* trail_table = BlobTable(trail, trail_stack, &trail_heap, &n_trail);
            arcloop::IrBlob stack[kStackBlobs + arcloop::kIrSceneMaxOwnBlobs];
            std::vector<IrBlob> heap;
            IrBlob* blobs = stack;
            const std::size_t capacity = n_trail + arcloop::kIrSceneMaxOwnBlobs;
            if (capacity > kStackBlobs + arcloop::kIrSceneMaxOwnBlobs) {
              heap.resize(capacity);
              blobs = heap.data();
            }
            const arcloop::IrSceneInput in = SceneInput(u, v, mirror_u, mirror_v, hotness, arc_on);
            const arcloop::IrSceneDecision d = arcloop::DecideIrScene(scene, in, uni, r.background_count(), trail_table,
                                                                      n_trail, blobs, capacity);
            const int flags = (arc_on ? arcloop::kFrameFlagArcOn : 0) | (d.visible ? arcloop::kFrameFlagArcVisible : 0);
            std::uint16_t* px = nullptr;
            py::bytes out = NewFrameMessage(r, flags, timestamp_ns, frame_index, job_line, layer, &px);
            const std::size_t pixels = static_cast<std::size_t>(r.width()) * static_cast<std::size_t>(r.height());
            {
              // the bytes object is ours alone until returned: the twin's other threads run meanwhile
              py::gil_scoped_release release;
              r.RenderOn(d.background, blobs, d.n_blobs, px, pixels);
            }
            return py::make_tuple(std::move(out), d.visible, d.delivered, flags);
          },
          py::arg("scene"), py::arg("uniforms"), py::arg("u"), py::arg("v"), py::arg("mirror_u"), py::arg("mirror_v"),
          py::arg("hotness"), py::arg("arc_on"), py::arg("trail"), py::arg("timestamp_ns"), py::arg("frame_index"),
          py::arg("job_line"), py::arg("layer"),
          "One whole frame: the scene's decisions (IrScene.decide) from the frame's uniforms and the arc's (u, v) "
          "and its mirror's (px; NaN: none), drawn into the camera-frame message (as render_message), its flags "
          "FRAME_FLAG_ARC_ON if arc_on and FRAME_FLAG_ARC_VISIBLE if the arc is drawn. Returns (message bytes, "
          "visible, delivered, flags). ValueError on bad uniforms or trail table, or no backgrounds held.");


  py::class_<arcloop::IrSceneConfig>(m, "IrScene",
                                     "The twin IR camera's scene parameters (RendererConfig's): what decide and "
                                     "IrRasterizer.render_scene use (arcloop/camera/ir_scene.h).")
      .def(py::init([](const py::kwargs& kw) {
             arcloop::IrSceneConfig c;
             for (const auto& item : kw) {
               const std::string key = py::str(item.first);
               bool known = false;
               for (const auto& [name, field] : SceneFields()) {
                 if (key == name) {
                   c.*field = item.second.cast<double>();
                   known = true;
                 }
               }
               if (!known) throw arcloop::InvalidArgument("IrScene: unknown parameter '" + key + "'");
             }
             return c;
           }),
           "IrScene(**parameters): RendererConfig's scene fields by name (unknown names: ValueError).")
      .def(
          "decide",
          [](const arcloop::IrSceneConfig& c, const DoubleArray& uniforms, double u, double v, double mirror_u,
             double mirror_v, double hotness, bool arc_on, std::size_t n_backgrounds,
             const DoubleArray& trail) {
            const double* uni = Uniforms(uniforms);
            arcloop::IrBlob trail_stack[kStackBlobs];
            std::vector<arcloop::IrBlob> trail_heap;
            std::size_t n_trail = 0;
            const arcloop::IrBlob* trail_table = BlobTable(trail, trail_stack, &trail_heap, &n_trail);
            std::vector<arcloop::IrBlob> blobs(n_trail + arcloop::kIrSceneMaxOwnBlobs);
            const arcloop::IrSceneInput in = SceneInput(u, v, mirror_u, mirror_v, hotness, arc_on);
            const arcloop::IrSceneDecision d =
                arcloop::DecideIrScene(c, in, uni, n_backgrounds, trail_table, n_trail, blobs.data(), blobs.size());
            py::array_t<double> table({static_cast<py::ssize_t>(d.n_blobs), static_cast<py::ssize_t>(8)});
            double* t = table.mutable_data();
            for (std::size_t k = 0; k < d.n_blobs; ++k) {
              const arcloop::IrBlob& b = blobs[k];
              const double row[8] = {b.u0, b.v0, b.amp, b.sigma_u, b.sigma_v, b.halo, b.halo_radius, b.reach};
              std::copy(row, row + 8, t + 8 * k);
            }
            return py::make_tuple(d.background, d.visible, d.delivered, table);
          },
          py::arg("uniforms"), py::arg("u"), py::arg("v"), py::arg("mirror_u"), py::arg("mirror_v"), py::arg("hotness"),
          py::arg("arc_on"), py::arg("n_backgrounds"), py::arg("trail"),
          "(background index, visible, delivered, (N, 8) blob table) of one frame: the core's decisions, for "
          "checking them against the renderer's reference.");
  py::tuple names(SceneFields().size());
  for (std::size_t k = 0; k < SceneFields().size(); ++k) names[k] = py::str(SceneFields()[k].first);
  m.attr("IR_SCENE_FIELDS") = names;   // IrScene's parameters: RendererConfig's fields of the same names
  m.attr("IR_SCENE_UNIFORMS") = arcloop::kIrSceneUniforms;
  m.attr("IR_SCENE_MAX_SPATTER") = arcloop::kIrSceneMaxSpatter;
}
