// arcloop.core.encode_frame_message / decode_frame_message: the C++ frame codec, so tests
// check arcloop.frames (Python) against the daemon's decoder byte for byte.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstring>
#include <string>

#include "arcloop/frame_message.h"
#include "arcloop/throw.h"
#include "bindings.h"

namespace py = pybind11;

ARCLOOP_PYBIND(frame_message) {
  m.def(
      "decode_frame_message",
      [](py::bytes data) {
        const std::string s = data;
        arcloop::FrameHeader h;
        cv::Mat img;
        const auto st = arcloop::DecodeFrameMessage(reinterpret_cast<const std::uint8_t*>(s.data()), s.size(), &h, &img);
        ARCLOOP_THROW_UNLESS(st == arcloop::FrameDecodeStatus::kOk, "frame message: ", arcloop::ToString(st));
        py::array out = h.pixel_type == 1 ? py::array(py::dtype::of<std::uint8_t>(), {img.rows, img.cols})
                                          : py::array(py::dtype::of<std::uint16_t>(), {img.rows, img.cols});
        std::memcpy(out.mutable_data(), img.data, img.total() * img.elemSize());
        py::dict meta;
        meta["index"] = h.index;
        meta["t_ns"] = h.t_ns;
        meta["job_line"] = h.job_line;
        meta["flags"] = h.flags;
        return py::make_tuple(out, meta);
      },
      py::arg("data"), "Decodes a camera frame message -> (pixels, {index, t_ns, job_line, flags}).");
  m.def(
      "encode_frame_message",
      [](py::array image, std::uint64_t index, std::int64_t t_ns, std::int32_t job_line, std::uint32_t flags) {
        ARCLOOP_THROW_UNLESS(image.ndim() == 2, "image must be 2-D");
        int type;
        if (image.dtype().is(py::dtype::of<std::uint8_t>())) type = CV_8UC1;
        else if (image.dtype().is(py::dtype::of<std::uint16_t>())) type = CV_16UC1;
        else throw arcloop::InvalidArgument("image must be uint8 or uint16");
        py::array c = py::array::ensure(image, py::array::c_style);
        cv::Mat img(static_cast<int>(c.shape(0)), static_cast<int>(c.shape(1)), type, const_cast<void*>(c.data()));
        arcloop::FrameHeader h;
        h.index = index;
        h.t_ns = t_ns;
        h.job_line = job_line;
        h.flags = flags;
        const std::string s = arcloop::EncodeFrameMessage(img, h);
        return py::bytes(s);
      },
      py::arg("image"), py::arg("index"), py::arg("t_ns"), py::arg("job_line") = -1, py::arg("flags") = 0,
      "Encodes a camera frame message (the daemon's layout).");
}
