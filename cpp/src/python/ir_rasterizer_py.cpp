// arcloop.core.IrRasterizer: the twin renderer's fast path (arcloop/camera/ir_rasterizer.h).
// NumPy in and out: a float32 background frame and an (N, 8) float64 blob table in, a uint16 frame out.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <vector>

#include "arcloop/camera/frame_message.h"
#include "arcloop/camera/ir_rasterizer.h"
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
            const std::size_t pixels = static_cast<std::size_t>(r.width()) * static_cast<std::size_t>(r.height());
            const std::size_t size = arcloop::kFrameHeaderSize + 2 * pixels;
            // A fresh bytes object is mutable until it is shared (the CPython idiom for building bytes).
            py::bytes out =
                py::reinterpret_steal<py::bytes>(PyBytes_FromStringAndSize(nullptr, static_cast<py::ssize_t>(size)));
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
            // the pixels follow the 40-byte header: 2-byte aligned in a bytes object's buffer
            if (r.RenderOn(background, table, n, reinterpret_cast<std::uint16_t*>(p + arcloop::kFrameHeaderSize),
                           pixels) != arcloop::IrRasterStatus::kOk)
              throw arcloop::InvalidArgument("background " + std::to_string(background) + ": " +
                                             std::to_string(r.background_count()) + " held (set_backgrounds)");
            return out;
          },
          py::arg("background"), py::arg("blobs"), py::arg("timestamp_ns"), py::arg("frame_index"),
          py::arg("job_line") = -1, py::arg("layer") = -1, py::arg("flags") = 0,
          "The camera-frame message (bytes, arcloop/camera/frame_message.h) of held background `background` plus "
          "the blobs (as render), clipped to the saturation given to set_backgrounds; the same pixels as render. "
          "ValueError on a background not held or a bad blob table.");
}
