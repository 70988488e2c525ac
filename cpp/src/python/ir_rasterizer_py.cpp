// arcloop.core.IrRasterizer: the twin renderer's fast path (arcloop/camera/ir_rasterizer.h).
// NumPy in and out: a float32 background frame and an (N, 8) float64 blob table in, a uint16 frame out.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <vector>

#include "arcloop/camera/ir_rasterizer.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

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
            if (!(blobs.ndim() == 2 && blobs.shape(1) == 8) && !(blobs.ndim() == 1 && blobs.shape(0) == 0))
              throw arcloop::InvalidArgument(
                  "blobs: expected an (N, 8) table (u0, v0, amp, sigma_u, sigma_v, halo, halo_radius, reach)");
            const auto n = static_cast<std::size_t>(blobs.ndim() == 2 ? blobs.shape(0) : 0);
            std::vector<IrBlob> table(n);
            const double* b = blobs.data();
            for (std::size_t k = 0; k < n; ++k)
              table[k] = IrBlob{b[8 * k], b[8 * k + 1], b[8 * k + 2], b[8 * k + 3],
                                b[8 * k + 4], b[8 * k + 5], b[8 * k + 6], b[8 * k + 7]};
            py::array_t<std::uint16_t> out({r.height(), r.width()});
            {
              py::gil_scoped_release release;   // the camera thread lets the emulator's threads run
              r.Render(background.data(), static_cast<std::size_t>(background.size()), table.data(), n,
                       saturation, out.mutable_data(), static_cast<std::size_t>(out.size()));
            }
            return out;
          },
          py::arg("background"), py::arg("blobs"), py::arg("saturation") = 65535.0,
          "The frame (height, width) uint16: background + the blobs in order, clipped to [0, saturation] and "
          "truncated. blobs: (N, 8) rows u0, v0 (px), amp (counts), sigma_u, sigma_v (px), halo (counts), "
          "halo_radius (px), reach (sigmas). ValueError on wrong shapes.");
}
