// The program arcloop-gv-camera end to end: frames written to its stdin, read back over GigE Vision
// by Aravis's own client (ArvCamera), each test in a network namespace of its own (gv_test_support.h).
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <fstream>
#include <memory>
#include <sstream>
#include <thread>

#include "gv_test_support.h"

namespace arcloop::testing {
namespace {

constexpr std::int64_t kT0Ns = 5'000'000'000;   // the twin's controller clock at the first frame
constexpr std::int64_t kDtNs = 33'333'333;      // 30 frames per controller second

/// Writes frames first..first+n-1 (frame k at kT0Ns + k kDtNs) at `rate` frames per wall second.
void Feed(GvCameraProcess& cam, std::uint64_t first, int n, double rate) {
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < n; ++i) {
    const std::uint64_t k = first + static_cast<std::uint64_t>(i);
    if (!cam.Write(FrameMessage(k, kT0Ns + static_cast<std::int64_t>(k) * kDtNs, PatternFrame(k)))) return;
    std::this_thread::sleep_until(start + std::chrono::duration<double>((i + 1) / rate));
  }
}

/// The frame index a buffer's timestamp stands for (-1 if it is not one of the fed times).
std::int64_t IndexOf(ArvBuffer* b) {
  const auto t = static_cast<std::int64_t>(arv_buffer_get_timestamp(b));
  if (t < kT0Ns || (t - kT0Ns) % kDtNs != 0) return -1;
  return (t - kT0Ns) / kDtNs;
}

bool SamePixels(ArvBuffer* b, const cv::Mat& want) {
  std::size_t size = 0;
  const void* data = arv_buffer_get_image_data(b, &size);
  return size == want.total() * want.elemSize() && std::memcmp(data, want.data, size) == 0;
}

TEST(GvCameraMain, StreamsEveryFrameOnceWithItsTimestampAtTheTwinsRate) {
  EnterPrivateNetwork();
  GvCameraProcess cam({"--width", "320", "--height", "240"});
  const auto ready = cam.ReadUntil("ready", 10.0);
  ASSERT_FALSE(ready.is_null()) << cam.Stderr();
  EXPECT_EQ(ready["address"], "127.0.0.1");
  EXPECT_EQ(ready["gvcp_port"], 3956);
  GvClient::Options o;
  o.packet_size = 8192;
  auto client_ptr = std::make_unique<GvClient>(o);
  GvClient& client = *client_ptr;
  ASSERT_TRUE(cam.WaitStreaming(true, 5.0));
  EXPECT_STREQ(arv_camera_get_device_id(client.camera(), nullptr), ready["device_id"].get<std::string>().c_str());

  // The stock e2e test's rate (--time-scale 5, 30 fps): 150 frames per wall second of 320 x 240 x 2 bytes.
  // At 600 (--time-scale 20) a host loaded by other suites loses frames in bursts: a GigE Vision stream
  // has no back-pressure (docs/results.md, the stock-cell path), which is what this test must not flake on.
  constexpr int kFrames = 450;
  constexpr double kRate = 150.0;
  const auto start = std::chrono::steady_clock::now();
  std::thread feeder([&] { Feed(cam, 0, kFrames, kRate); });
  int got = 0, bad_pixels = 0, out_of_order = 0, bad_status = 0;
  guint64 last_id = 0;
  int id_jumps = 0;
  for (; got < kFrames; ++got) {
    ArvBuffer* b = client.Pop(2.0);
    if (b == nullptr) break;
    if (arv_buffer_get_status(b) != ARV_BUFFER_STATUS_SUCCESS) ++bad_status;
    const std::int64_t k = IndexOf(b);
    if (k != got) ++out_of_order;  // none dropped, none repeated, in order
    else if (!SamePixels(b, PatternFrame(static_cast<std::uint64_t>(k)))) ++bad_pixels;
    const guint64 id = arv_buffer_get_frame_id(b);
    if (got > 0 && id != last_id + 1) ++id_jumps;
    last_id = id;
    client.Recycle(b);
  }
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  feeder.join();
  EXPECT_EQ(got, kFrames);
  EXPECT_EQ(bad_status, 0);
  EXPECT_EQ(out_of_order, 0);
  EXPECT_EQ(bad_pixels, 0);
  EXPECT_EQ(id_jumps, 0);
  EXPECT_EQ(client.Pop(0.3), nullptr) << "a frame nobody fed";
  const auto stats = client.Statistics();
  EXPECT_EQ(stats[0], static_cast<guint64>(kFrames));
  EXPECT_EQ(stats[1], 0u);
  std::printf("[ rate     ] %d frames of 320x240 Mono16 in %.2f s wall: %.0f frames/s (fed at %.0f)\n", got, wall_s,
              got / wall_s, kRate);
  RecordProperty("frames_per_s", static_cast<int>(got / wall_s));

  client_ptr.reset();  // the client lets go while the camera still answers
  cam.CloseInput();
  const auto stopped = cam.ReadUntil("stopped", 5.0);
  ASSERT_FALSE(stopped.is_null());
  EXPECT_EQ(stopped["reason"], "eof");
  EXPECT_EQ(stopped["frames_received"], kFrames);
  EXPECT_EQ(stopped["frames_sent"], kFrames);
  EXPECT_EQ(stopped["frames_without_client"], 0);
  EXPECT_EQ(cam.Wait(5.0), 0);
}

TEST(GvCameraMain, SendsNothingTheTwinDidNotRender) {
  EnterPrivateNetwork();
  GvCameraProcess cam({});
  ASSERT_FALSE(cam.ReadUntil("ready", 10.0).is_null()) << cam.Stderr();
  GvClient::Options o;
  o.frame_rate = 50.0;  // a free-running fake camera would now send 50 frames a second of its own
  GvClient client(o);
  ASSERT_TRUE(cam.WaitStreaming(true, 5.0));
  EXPECT_EQ(client.Pop(1.0), nullptr) << "the camera made a frame up";
  Feed(cam, 100, 3, 100.0);
  for (std::int64_t k = 100; k < 103; ++k) {
    ArvBuffer* b = client.Pop(2.0);
    ASSERT_NE(b, nullptr) << "frame " << k;
    EXPECT_EQ(IndexOf(b), k);
    EXPECT_TRUE(SamePixels(b, PatternFrame(static_cast<std::uint64_t>(k))));
    client.Recycle(b);
  }
  EXPECT_EQ(client.Pop(0.5), nullptr);
}

TEST(GvCameraMain, RepeatedOrOlderFrameIndicesAreNotSentAgain) {
  EnterPrivateNetwork();
  GvCameraProcess cam({});
  ASSERT_FALSE(cam.ReadUntil("ready", 10.0).is_null()) << cam.Stderr();
  auto client_ptr = std::make_unique<GvClient>(GvClient::Options{});
  GvClient& client = *client_ptr;
  ASSERT_TRUE(cam.WaitStreaming(true, 5.0));
  for (std::uint64_t k : {0, 1, 1, 0, 2, 5})
    ASSERT_TRUE(cam.Write(FrameMessage(k, kT0Ns + static_cast<std::int64_t>(k) * kDtNs, PatternFrame(k))));
  for (std::int64_t k : {0, 1, 2, 5}) {
    ArvBuffer* b = client.Pop(2.0);
    ASSERT_NE(b, nullptr) << "frame " << k;
    EXPECT_EQ(IndexOf(b), k);
    client.Recycle(b);
  }
  EXPECT_EQ(client.Pop(0.3), nullptr);
  client_ptr.reset();
  cam.CloseInput();
  const auto stopped = cam.ReadUntil("stopped", 5.0);
  ASSERT_FALSE(stopped.is_null());
  EXPECT_EQ(stopped["frames_sent"], 4);
  EXPECT_EQ(stopped["frames_repeated"], 2);
  EXPECT_EQ(stopped["twin_index_gaps"], 2);  // 3 and 4: the renderer's dropouts
}

TEST(GvCameraMain, Mono8AndARegionAsTheClientAsks) {
  EnterPrivateNetwork();
  GvCameraProcess cam({});
  ASSERT_FALSE(cam.ReadUntil("ready", 10.0).is_null()) << cam.Stderr();
  GvClient::Options o;
  o.pixel_format = "Mono8";
  o.x = 16;
  o.y = 8;
  o.width = 200;
  o.height = 100;
  GvClient client(o);
  ASSERT_EQ(client.payload(), 200u * 100u);
  ASSERT_TRUE(cam.WaitStreaming(true, 5.0));
  Feed(cam, 7, 2, 100.0);
  for (std::uint64_t k = 7; k < 9; ++k) {
    ArvBuffer* b = client.Pop(2.0);
    ASSERT_NE(b, nullptr);
    EXPECT_EQ(arv_buffer_get_image_pixel_format(b), ARV_PIXEL_FORMAT_MONO_8);
    gint x, y, w, h;
    arv_buffer_get_image_region(b, &x, &y, &w, &h);
    EXPECT_EQ(x, 16);
    EXPECT_EQ(y, 8);
    EXPECT_EQ(w, 200);
    EXPECT_EQ(h, 100);
    const cv::Mat full = PatternFrame(k);
    cv::Mat want(100, 200, CV_8UC1);
    for (int r = 0; r < 100; ++r)
      for (int c = 0; c < 200; ++c)
        want.at<std::uint8_t>(r, c) = static_cast<std::uint8_t>(full.at<std::uint16_t>(8 + r, 16 + c) >> 8);
    EXPECT_TRUE(SamePixels(b, want));
    client.Recycle(b);
  }
}

/// The inodes of the UDP sockets process `pid` holds.
std::vector<std::string> SocketInodes(pid_t pid) {
  std::vector<std::string> out;
  const std::string dir = "/proc/" + std::to_string(pid) + "/fd";
  for (int fd = 0; fd < 256; ++fd) {
    char link[128];
    const ssize_t n = ::readlink((dir + "/" + std::to_string(fd)).c_str(), link, sizeof link - 1);
    if (n <= 0) continue;
    link[n] = '\0';
    const std::string s(link);
    if (s.rfind("socket:[", 0) == 0) out.push_back(s.substr(8, s.size() - 9));
  }
  return out;
}

TEST(GvCameraMain, EverySocketIsOnLoopback) {
  EnterPrivateNetwork();
  GvCameraProcess cam({});
  const auto ready = cam.ReadUntil("ready", 10.0);
  ASSERT_FALSE(ready.is_null()) << cam.Stderr();
  EXPECT_EQ(ready["replaced_sockets"], 1);  // Aravis's discovery socket on 255.255.255.255:3956
  const auto inodes = SocketInodes(cam.pid());
  std::ifstream udp("/proc/" + std::to_string(cam.pid()) + "/net/udp");
  std::string line;
  std::getline(udp, line);  // header
  int mine = 0, gvcp = 0;
  while (std::getline(udp, line)) {
    std::istringstream is(line);
    std::string sl, local, remote, st, queues, tr, retr, uid, timeout, inode;
    is >> sl >> local >> remote >> st >> queues >> tr >> retr >> uid >> timeout >> inode;
    if (std::find(inodes.begin(), inodes.end(), inode) == inodes.end()) continue;
    ++mine;
    EXPECT_EQ(local.substr(0, 8), "0100007F") << "a socket on " << local;  // 127.0.0.1, little-endian hex
    if (local == "0100007F:0F74") ++gvcp;                                 // :3956
  }
  EXPECT_GE(mine, 3);  // GVCP, Aravis's GVSP socket, ours (and the replaced discovery socket)
  EXPECT_EQ(gvcp, 1);
}

TEST(GvCameraMain, APortTakenByAnotherCameraIsAClearError) {
  EnterPrivateNetwork();
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(3956);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0) << "3956 already taken";
  GvCameraProcess cam({});
  EXPECT_EQ(cam.Wait(10.0), 3);
  const std::string err = cam.Stderr();
  EXPECT_NE(err.find("127.0.0.1:3956"), std::string::npos) << err;
  ::close(fd);
}

TEST(GvCameraMain, StopsOnSigtermAndOnInputOutOfStep) {
  EnterPrivateNetwork();
  {
    GvCameraProcess cam({});
    ASSERT_FALSE(cam.ReadUntil("ready", 10.0).is_null()) << cam.Stderr();
    ::kill(cam.pid(), SIGTERM);
    const auto stopped = cam.ReadUntil("stopped", 5.0);
    ASSERT_FALSE(stopped.is_null());
    EXPECT_EQ(stopped["reason"], "signal");
    EXPECT_EQ(cam.Wait(5.0), 0);
  }
  {
    GvCameraProcess cam({});
    ASSERT_FALSE(cam.ReadUntil("ready", 10.0).is_null()) << cam.Stderr();
    ASSERT_TRUE(cam.Write(std::string(64, 'x')));
    EXPECT_EQ(cam.Wait(5.0), 4);
    EXPECT_NE(cam.Stderr().find("not a sequence of camera-frame messages"), std::string::npos);
  }
  {
    GvCameraProcess cam({"--width", "0"});
    EXPECT_EQ(cam.Wait(5.0), 2);
    EXPECT_NE(cam.Stderr().find("--width"), std::string::npos);
  }
}

}  // namespace
}  // namespace arcloop::testing
