// GvTwinCamera in this process: what it counts and what it reads of the client's registers.
#include "arcloop/twin_camera/gv_twin_camera.h"

#include <gtest/gtest.h>

#include "arcloop/twin_camera/gvsp_packet.h"
#include "arcloop/util/throw.h"
#include "gv_test_support.h"

namespace arcloop::twin_camera {
namespace {

using arcloop::testing::EnterPrivateNetwork;
using arcloop::testing::GvClient;
using arcloop::testing::PatternFrame;

FrameHeader At(std::uint64_t index) {
  FrameHeader h;
  h.frame_index = index;
  h.timestamp_ns = 1'000'000 + static_cast<std::int64_t>(index) * 1000;
  return h;
}

TEST(GvTwinCamera, RefusesABadConfigBeforeBindingAnything) {
  GvTwinCameraConfig c;
  c.address = "192.0.2.2";
  EXPECT_THROW(GvTwinCamera{c}, InvalidArgument);
  c = GvTwinCameraConfig{};
  c.serial = "SIXTEEN_CHARS_XX";
  EXPECT_THROW(GvTwinCamera{c}, InvalidArgument);
  c = GvTwinCameraConfig{};
  c.packet_size = 100;
  EXPECT_THROW(GvTwinCamera{c}, InvalidArgument);
}

TEST(GvTwinCamera, WithoutAClientFramesAreCountedNotSent) {
  EnterPrivateNetwork();
  GvTwinCamera cam(GvTwinCameraConfig{});
  EXPECT_FALSE(cam.stream_state().streaming);
  EXPECT_EQ(cam.Send(At(0), PatternFrame(0)), GvSendResult::kNoClient);
  EXPECT_EQ(cam.Send(At(1), PatternFrame(1)), GvSendResult::kNoClient);
  EXPECT_EQ(cam.Send(At(1), PatternFrame(1)), GvSendResult::kRepeated);
  EXPECT_EQ(cam.Send(At(2), PatternFrame(2, 160, 120)), GvSendResult::kBadFrame);
  EXPECT_EQ(cam.stats().frames_received, 3u);
  EXPECT_EQ(cam.stats().frames_without_client, 2u);
  EXPECT_EQ(cam.stats().frames_repeated, 1u);
  EXPECT_EQ(cam.stats().frames_rejected, 1u);
  EXPECT_EQ(cam.stats().frames_sent, 0u);
  EXPECT_EQ(cam.replaced_sockets(), 1);
}

TEST(GvTwinCamera, StreamStateIsWhatTheClientProgrammed) {
  EnterPrivateNetwork();
  GvTwinCamera cam(GvTwinCameraConfig{});
  GvClient::Options o;
  o.packet_size = 4000;
  o.pixel_format = "Mono8";
  GvClient client(o);
  const GvStreamState s = cam.stream_state();
  EXPECT_TRUE(s.streaming);
  EXPECT_EQ(s.destination_ip, 0x7f000001u);
  EXPECT_NE(s.destination_port, 0);
  EXPECT_EQ(s.packet_size, 4000u);
  EXPECT_EQ(s.pixel_format, kPixelFormatMono8);
  EXPECT_EQ(cam.Send(At(0), PatternFrame(0)), GvSendResult::kSent);
  ArvBuffer* b = client.Pop(2.0);
  ASSERT_NE(b, nullptr);
  EXPECT_EQ(arv_buffer_get_timestamp(b), 1'000'000u);
  EXPECT_EQ(arv_buffer_get_status(b), ARV_BUFFER_STATUS_SUCCESS);
  client.Recycle(b);
  // 320 x 240 Mono8 in (4000 - 36)-byte payloads: 20 payload packets, a leader and a trailer.
  EXPECT_EQ(cam.stats().packets_sent, 22u);
}

}  // namespace
}  // namespace arcloop::twin_camera
