// arcloop.core frame messages: the C++ decoder/encoder of arcloop/frame_message.h, so tests can
// check that the Python (arcloop.frames) and C++ layouts agree.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstring>
#include <string>

#include "arcloop/camera/frame_message.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

ARCLOOP_PYBIND(frame_message) {
  m.attr("FRAME_HEADER_SIZE") = arcloop::kFrameHeaderSize;
  m.def(
      "decode_frame_message",
      [](py::bytes message) {
        std::string data = message;
        arcloop::FrameHeader h;
        cv::Mat px;
        const auto status = arcloop::DecodeFrameMessage(data, &h, &px);
        ARCLOOP_THROW_UNLESS(status == arcloop::FrameDecodeStatus::kOk, "frame message: ", arcloop::ToString(status));
        py::dict head;
        head["version"] = h.version;
        head["header_size"] = h.header_size;
        head["width"] = h.width;
        head["height"] = h.height;
        head["dtype"] = h.dtype;
        head["flags"] = h.flags;
        head["timestamp_ns"] = h.timestamp_ns;
        head["frame_index"] = h.frame_index;
        head["job_line"] = h.job_line;
        head["layer"] = h.layer;
        py::array out;
        if (h.dtype == arcloop::kFrameDtypeUint16) {
          py::array_t<std::uint16_t> a({static_cast<py::ssize_t>(h.height), static_cast<py::ssize_t>(h.width)});
          std::memcpy(a.mutable_data(), px.data, px.total() * px.elemSize());
          out = a;
        } else {
          py::array_t<std::uint8_t> a({static_cast<py::ssize_t>(h.height), static_cast<py::ssize_t>(h.width)});
          std::memcpy(a.mutable_data(), px.data, px.total() * px.elemSize());
          out = a;
        }
        return py::make_tuple(head, out);
      },
      py::arg("message"),
      "Decodes a camera-frame message with the C++ decoder: (header dict, pixels). ValueError if malformed.");
  m.def(
      "encode_frame_message",
      [](py::array pixels, std::int64_t timestamp_ns, std::uint64_t frame_index, std::int32_t job_line,
         std::int32_t layer, std::uint8_t flags) {
        ARCLOOP_THROW_UNLESS(pixels.ndim() == 2, "pixels: expected a 2-D array, got ", pixels.ndim(), " dimensions");
        const py::dtype dt = pixels.dtype();
        const bool u16 = dt.kind() == 'u' && dt.itemsize() == 2;
        const bool u8 = dt.kind() == 'u' && dt.itemsize() == 1;
        ARCLOOP_THROW_UNLESS(u16 || u8, "pixels: expected uint16 or uint8, got kind ", dt.kind(), " itemsize ",
                             dt.itemsize());
        const int type = u16 ? CV_16UC1 : CV_8UC1;
        py::array c = py::array::ensure(pixels, py::array::c_style);
        cv::Mat px(static_cast<int>(c.shape(0)), static_cast<int>(c.shape(1)), type, const_cast<void*>(c.data()));
        arcloop::FrameHeader h;
        h.timestamp_ns = timestamp_ns;
        h.frame_index = frame_index;
        h.job_line = job_line;
        h.layer = layer;
        h.flags = flags;
        return py::bytes(arcloop::EncodeFrameMessage(h, px));
      },
      py::arg("pixels"), py::arg("timestamp_ns"), py::arg("frame_index"), py::arg("job_line") = -1,
      py::arg("layer") = -1, py::arg("flags") = 0, "Encodes a camera-frame message with the C++ encoder.");
}
