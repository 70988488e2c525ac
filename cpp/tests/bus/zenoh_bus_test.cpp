// The Zenoh bus on the embedded CPython: two sessions in this process over loopback TCP,
// and the C++ -> Python -> C++ echo through a real Python Zenoh peer process.
#include "arcloop/bus/zenoh_bus.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "../support/python_environment.h"
#include "../support/subprocess.h"

namespace arcloop {
namespace {

const auto* const kEnv = ::testing::AddGlobalTestEnvironment(new testing::PythonEnvironment);

using Clock = std::chrono::steady_clock;

// Collects samples from callbacks; waits with a timeout.
class Inbox {
 public:
  void Push(const Sample& s) {
    std::lock_guard<std::mutex> lock(mu_);
    samples_.push_back(s);
    cv_.notify_all();
  }
  bool WaitFor(size_t n, double timeout_s) {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] { return samples_.size() >= n; });
  }
  std::vector<Sample> Take() {
    std::lock_guard<std::mutex> lock(mu_);
    return samples_;
  }
  size_t Size() {
    std::lock_guard<std::mutex> lock(mu_);
    return samples_.size();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<Sample> samples_;
};

struct BusPair {
  std::string endpoint;
  std::unique_ptr<Bus> a;  // listens
  std::unique_ptr<Bus> b;  // connects to a
  BusPair() {
    endpoint = "tcp/127.0.0.1:" + std::to_string(testing::FreeTcpPort());
    ZenohOptions la;
    la.listen = {endpoint};
    a = OpenZenohBus(la);
    ZenohOptions lb;
    lb.connect = {endpoint};
    b = OpenZenohBus(lb);
  }
  ~BusPair() {
    b->Close();
    a->Close();
  }
};

// Publishes `payload` until `inbox` has at least one sample (routes take a moment to form).
bool PublishUntilHeard(Publisher& pub, Inbox& inbox, const std::string& payload, double timeout_s) {
  const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (Clock::now() < deadline) {
    pub.Put(payload);
    if (inbox.WaitFor(1, 0.05)) return true;
  }
  return false;
}

TEST(ZenohBus, PublishesBinaryPayloadsBetweenSessions) {
  BusPair pair;
  Inbox inbox;
  auto sub = pair.b->Subscribe("arcloop/test/data/**", [&](const Sample& s) { inbox.Push(s); });
  auto pub = pair.a->DeclarePublisher("arcloop/test/data/x", Delivery::kReliable);
  const std::string payload("a\0b\xff", 4);
  ASSERT_TRUE(PublishUntilHeard(*pub, inbox, payload, 10.0));
  const auto got = inbox.Take();
  EXPECT_EQ(got.front().key, "arcloop/test/data/x");
  EXPECT_EQ(got.front().payload, payload);
  EXPECT_EQ(got.front().payload.size(), 4u);
  EXPECT_FALSE(got.front().is_delete);
}

TEST(ZenohBus, QueryableAnswersAndReportsHandlerErrors) {
  BusPair pair;
  auto ok = pair.a->DeclareQueryable("arcloop/test/echo", [](const Query& q) {
    return QueryAnswer{q.parameters + "|" + q.payload};
  });
  auto bad = pair.a->DeclareQueryable("arcloop/test/fail", [](const Query&) -> QueryAnswer {
    throw std::runtime_error("no such layer");
  });
  std::vector<Reply> replies;
  const auto deadline = Clock::now() + std::chrono::seconds(10);
  while (replies.empty() && Clock::now() < deadline) replies = pair.b->Get("arcloop/test/echo?n=3", "body", 1.0);
  ASSERT_EQ(replies.size(), 1u);
  EXPECT_TRUE(replies[0].ok);
  EXPECT_EQ(replies[0].key, "arcloop/test/echo");
  EXPECT_EQ(replies[0].payload, "n=3|body");
  const auto errors = pair.b->Get("arcloop/test/fail", "", 2.0);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_FALSE(errors[0].ok);
  EXPECT_EQ(errors[0].payload, "no such layer");
}

TEST(ZenohBus, LivelinessTokenAppearsAndDisappears) {
  BusPair pair;
  Inbox inbox;
  auto watch = pair.b->SubscribeLiveliness("arcloop/test/alive/**", [&](const Sample& s) { inbox.Push(s); }, true);
  auto token = pair.a->DeclareLivelinessToken("arcloop/test/alive/daemon");
  ASSERT_TRUE(inbox.WaitFor(1, 10.0));
  EXPECT_EQ(inbox.Take()[0].key, "arcloop/test/alive/daemon");
  EXPECT_FALSE(inbox.Take()[0].is_delete);
  token->Undeclare();
  ASSERT_TRUE(inbox.WaitFor(2, 10.0));
  EXPECT_TRUE(inbox.Take()[1].is_delete);
}

TEST(ZenohBus, CloseIsIdempotentAndHandlesMayOutliveIt) {
  ZenohOptions opts;
  opts.listen = {"tcp/127.0.0.1:" + std::to_string(testing::FreeTcpPort())};
  auto bus = OpenZenohBus(opts);
  auto sub = bus->Subscribe("arcloop/test/x", [](const Sample&) {});
  auto pub = bus->DeclarePublisher("arcloop/test/x", Delivery::kBestEffort);
  auto token = bus->DeclareLivelinessToken("arcloop/test/alive/x");
  bus->Close();
  bus->Close();
  EXPECT_FALSE(pub->Put("after close"));
  EXPECT_FALSE(bus->Put("arcloop/test/x", "after close", Delivery::kReliable));
  EXPECT_THROW(bus->Subscribe("arcloop/test/y", [](const Sample&) {}), std::runtime_error);
  sub.reset();  // undeclaring after Close is a no-op, not a crash
  token->Undeclare();
}

TEST(ZenohBus, BadEndpointIsAClearError) {
  ZenohOptions opts;
  opts.listen = {"tcp/999.1.1.1:notaport"};
  try {
    OpenZenohBus(opts);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open the Zenoh session"), std::string::npos) << e.what();
  }
}

// Must show (issue 2): 10,000 messages C++ -> Python subscriber -> 10,000 echoes back, in order.
TEST(ZenohBus, TenThousandEchoesThroughAPythonPeerArriveInOrder) {
  constexpr int kCount = 10000;
  const std::string endpoint = "tcp/127.0.0.1:" + std::to_string(testing::FreeTcpPort());
  ZenohOptions opts;
  opts.listen = {endpoint};
  auto bus = OpenZenohBus(opts);

  std::mutex mu;
  std::condition_variable cv;
  std::vector<int> received;
  int warmups = 0;
  auto sub = bus->Subscribe("arcloop/test/pong", [&](const Sample& s) {
    std::lock_guard<std::mutex> lock(mu);
    if (s.payload.rfind("warmup", 0) == 0) ++warmups;
    else received.push_back(std::stoi(s.payload));
    cv.notify_all();
  });
  auto pub = bus->DeclarePublisher("arcloop/test/ping", Delivery::kReliable);

  testing::Subprocess echo({"env", std::string("PYTHONPATH=") + ARCLOOP_SOURCE_DIR + "/python/supervisor",
                            ARCLOOP_PYTHON_EXECUTABLE, "-m", "arcloop.bus.echo", "--connect", endpoint, "--in",
                            "arcloop/test/ping", "--out", "arcloop/test/pong"});
  ASSERT_TRUE(echo.WaitForLine("ready", 20.0)) << "the Python echo peer did not start";
  // Warm up until the round trip works end to end (routes are declared asynchronously).
  bool heard = false;
  for (int i = 0; i < 400 && !heard; ++i) {
    pub->Put("warmup");
    std::unique_lock<std::mutex> lock(mu);
    heard = cv.wait_for(lock, std::chrono::milliseconds(50), [&] { return warmups > 0; });
  }
  ASSERT_TRUE(heard) << "no echo from the Python peer";

  for (int i = 0; i < kCount; ++i) ASSERT_TRUE(pub->Put(std::to_string(i)));
  {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait_for(lock, std::chrono::seconds(60), [&] { return static_cast<int>(received.size()) >= kCount; });
  }
  sub->Undeclare();
  std::lock_guard<std::mutex> lock(mu);
  ASSERT_EQ(static_cast<int>(received.size()), kCount);
  for (int i = 0; i < kCount; ++i) ASSERT_EQ(received[i], i) << "out of order at " << i;
  EXPECT_EQ(echo.Stop(SIGTERM, 5.0), 0);
  bus->Close();
}

}  // namespace
}  // namespace arcloop
