// arcloop.core frame messages: the layout of arcloop/camera/frame_message.h, the only one
// (arcloop.bus.frames wraps these functions). Both directions copy the pixels once at most:
// encode writes straight into the bytes object it returns, decode returns a view of the message.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstring>
#include <string>

#include "arcloop/camera/frame_message.h"
#include "arcloop/util/throw.h"
#include "bindings.h"

namespace py = pybind11;

namespace {

using arcloop::FrameHeader;

// ValueError with the C++ status text (FrameError in arcloop.bus.frames); thrown directly, not
// through ARCLOOP_THROW_UNLESS, so the text is only what a user needs.
[[noreturn]] void Malformed(const std::string& what) { throw arcloop::InvalidArgument("frame message: " + what); }
void RequirePixels(bool ok, const std::string& what) {
  if (!ok) throw arcloop::InvalidArgument("pixels: " + what);
}

py::tuple Decode(const py::object& message) {
  // One buffer export, held by the memoryview that becomes the pixel view's base: the message
  // cannot be freed or resized while the pixels are in use.
  py::object view = py::reinterpret_steal<py::object>(PyMemoryView_FromObject(message.ptr()));
  if (!view) throw py::error_already_set();
  const Py_buffer* buf = PyMemoryView_GET_BUFFER(view.ptr());
  if (!PyBuffer_IsContiguous(buf, 'C')) Malformed("not a contiguous buffer");
  const std::string_view data(static_cast<const char*>(buf->buf), static_cast<std::size_t>(buf->len));
  FrameHeader h;
  cv::Mat px;
  const auto status = arcloop::DecodeFrameMessage(data, &h, &px);
  if (status != arcloop::FrameDecodeStatus::kOk)
    Malformed(std::string(arcloop::ToString(status)) + " (" + std::to_string(data.size()) + " bytes)");
  const bool u16 = h.dtype == arcloop::kFrameDtypeUint16;
  const py::ssize_t item = u16 ? 2 : 1;
  py::array pixels(u16 ? py::dtype::of<std::uint16_t>() : py::dtype::of<std::uint8_t>(),
                   {static_cast<py::ssize_t>(h.height), static_cast<py::ssize_t>(h.width)},
                   {static_cast<py::ssize_t>(h.width) * item, item}, px.data, view);
  if (buf->readonly) pixels.attr("setflags")(py::arg("write") = false);  // a view of immutable bytes
  return py::make_tuple(h, pixels);
}

py::bytes Encode(const py::array& pixels, std::int64_t timestamp_ns, std::uint64_t frame_index, std::int32_t job_line,
                 std::int32_t layer, std::uint8_t flags) {
  const py::dtype dt = pixels.dtype();
  const bool u16 = dt.kind() == 'u' && dt.itemsize() == 2;
  const bool u8 = dt.kind() == 'u' && dt.itemsize() == 1;
  RequirePixels(pixels.ndim() == 2 && (u16 || u8) && dt.byteorder() != '>',
                "expected a 2-D uint16 or uint8 array, got " + py::str(dt).cast<std::string>() + " with " +
                    std::to_string(pixels.ndim()) + " dimensions");
  const py::ssize_t rows = pixels.shape(0), cols = pixels.shape(1);  // their range: FrameMessageSize
  // Rows may be strided (a cv::Mat step); only gaps inside a row or reversed rows need a copy.
  const bool rows_ok = pixels.strides(1) == dt.itemsize() && pixels.strides(0) >= cols * dt.itemsize();
  const py::array a = rows_ok ? pixels : py::array::ensure(pixels, py::array::c_style);
  const cv::Mat px(static_cast<int>(rows), static_cast<int>(cols), u16 ? CV_16UC1 : CV_8UC1,
                   const_cast<void*>(a.data()), static_cast<std::size_t>(a.strides(0)));
  FrameHeader h;
  h.timestamp_ns = timestamp_ns;
  h.frame_index = frame_index;
  h.job_line = job_line;
  h.layer = layer;
  h.flags = flags;
  const std::size_t size = arcloop::FrameMessageSize(px);
  // A fresh bytes object is mutable until it is shared (the CPython idiom for building bytes).
  py::bytes out = py::reinterpret_steal<py::bytes>(PyBytes_FromStringAndSize(nullptr, static_cast<py::ssize_t>(size)));
  if (!out) throw py::error_already_set();
  arcloop::EncodeFrameMessage(h, px, PyBytes_AS_STRING(out.ptr()), size);
  return out;
}

}  // namespace

ARCLOOP_PYBIND(frame_message) {
  m.attr("FRAME_MAGIC") = py::bytes(arcloop::kFrameMagic, sizeof(arcloop::kFrameMagic));
  m.attr("FRAME_VERSION") = arcloop::kFrameVersion;
  m.attr("FRAME_HEADER_SIZE") = arcloop::kFrameHeaderSize;
  m.attr("FRAME_DTYPE_UINT16") = arcloop::kFrameDtypeUint16;
  m.attr("FRAME_DTYPE_UINT8") = arcloop::kFrameDtypeUint8;
  m.attr("FRAME_FLAG_ARC_ON") = arcloop::kFrameFlagArcOn;
  m.attr("FRAME_FLAG_ARC_VISIBLE") = arcloop::kFrameFlagArcVisible;

  py::class_<FrameHeader>(m, "FrameHeader", "The header of a camera-frame message (frame_message.h).")
      .def(py::init<>())
      .def_readwrite("version", &FrameHeader::version)
      .def_readwrite("header_size", &FrameHeader::header_size, "bytes before the pixels")
      .def_readwrite("width", &FrameHeader::width, "pixels per row")
      .def_readwrite("height", &FrameHeader::height, "rows")
      .def_readwrite("dtype", &FrameHeader::dtype, "FRAME_DTYPE_UINT16 or FRAME_DTYPE_UINT8")
      .def_readwrite("flags", &FrameHeader::flags, "FRAME_FLAG_* bits")
      .def_readwrite("timestamp_ns", &FrameHeader::timestamp_ns, "exposure time (ns, the sender's clock)")
      .def_readwrite("frame_index", &FrameHeader::frame_index, "counts every frame taken (gaps = drops)")
      .def_readwrite("job_line", &FrameHeader::job_line, "controller job line at exposure (-1 unknown)")
      .def_readwrite("layer", &FrameHeader::layer, "layer being built (-1 unknown)")
      .def_property_readonly("arc_on", [](const FrameHeader& h) { return (h.flags & arcloop::kFrameFlagArcOn) != 0; })
      .def_property_readonly("arc_visible",
                             [](const FrameHeader& h) { return (h.flags & arcloop::kFrameFlagArcVisible) != 0; })
      .def("__repr__", [](const FrameHeader& h) {
        return "FrameHeader(width=" + std::to_string(h.width) + ", height=" + std::to_string(h.height) +
               ", dtype=" + std::to_string(h.dtype) + ", flags=" + std::to_string(h.flags) +
               ", timestamp_ns=" + std::to_string(h.timestamp_ns) + ", frame_index=" + std::to_string(h.frame_index) +
               ", job_line=" + std::to_string(h.job_line) + ", layer=" + std::to_string(h.layer) + ")";
      });

  m.def("decode_frame_message", &Decode, py::arg("message"),
        "(FrameHeader, pixels) of a camera-frame message (any bytes-like object); the pixels are a view of the "
        "message, read-only when it is. ValueError 'frame message: ...' if malformed.");
  m.def("encode_frame_message", &Encode, py::arg("pixels"), py::arg("timestamp_ns"), py::arg("frame_index"),
        py::arg("job_line") = -1, py::arg("layer") = -1, py::arg("flags") = 0,
        "The camera-frame message (bytes) of a 2-D uint16 or uint8 image (height, width). ValueError otherwise.");
}
