// JobLineTimeline and SegmentLines (job_line_timeline.h): the job line at a time, the ring's limits,
// a reader racing the writer, and the segment a job line drives.
#include "arcloop/daemon/job_line_timeline.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <thread>

#include "arcloop/util/throw.h"

namespace arcloop::daemon {
namespace {

TEST(JobLineTimeline, ALineHoldsFromItsFirstPacketToTheNext) {
  JobLineTimeline timeline(16);
  EXPECT_EQ(timeline.LineAt(1.0), JobLineTimeline::kNoLine);  // nothing pushed yet
  timeline.Push(1.0, 5);
  timeline.Push(1.5, 6);
  timeline.Push(2.0, JobLineTimeline::kNoLine);  // the job ended
  EXPECT_EQ(timeline.pushed(), 3u);
  EXPECT_EQ(timeline.LineAt(0.99), JobLineTimeline::kNoLine);  // before the first packet
  EXPECT_EQ(timeline.LineAt(1.0), 5);                          // at a packet: that packet's line
  EXPECT_EQ(timeline.LineAt(1.49), 5);
  EXPECT_EQ(timeline.LineAt(1.5), 6);
  EXPECT_EQ(timeline.LineAt(1.99), 6);
  EXPECT_EQ(timeline.LineAt(2.0), JobLineTimeline::kNoLine);
  EXPECT_EQ(timeline.LineAt(100.0), JobLineTimeline::kNoLine);  // after the newest: it holds
}

TEST(JobLineTimeline, KeepsTheNewestCapacityMinusOnePackets) {
  JobLineTimeline timeline(4);
  for (int i = 0; i < 10; ++i) timeline.Push(i, 100 + i);
  // The slot the writer fills next is not read: packets 7, 8 and 9 are searched.
  EXPECT_EQ(timeline.LineAt(9.5), 109);
  EXPECT_EQ(timeline.LineAt(7.0), 107);
  EXPECT_EQ(timeline.LineAt(6.5), JobLineTimeline::kNoLine);  // older than the ring holds
  EXPECT_THROW(JobLineTimeline(1), InvalidArgument);
}

TEST(JobLineTimeline, AReaderRacingTheWriterGetsTheRightLineOrNone) {
  // Packet i at t = i runs line i % 1000; the writer keeps pushing while a reader asks for times the
  // writer is about to overwrite.
  JobLineTimeline timeline(64);
  std::atomic<bool> stop{false};
  std::thread writer([&] {
    for (std::int64_t i = 0; !stop.load(); ++i) timeline.Push(static_cast<double>(i), static_cast<int>(i % 1000));
  });
  while (timeline.pushed() < 128) std::this_thread::yield();  // the ring full once over
  long answered = 0, wrong = 0;
  for (int query = 0; query < 50000; ++query) {
    const std::uint64_t head = timeline.pushed();
    for (std::uint64_t back : {1u, 30u, 62u, 63u, 64u}) {
      if (back > head) continue;
      const std::uint64_t i = head - back;
      const int line = timeline.LineAt(static_cast<double>(i) + 0.5);
      if (line == JobLineTimeline::kNoLine) continue;  // overwritten meanwhile: no answer, never a wrong one
      ++answered;
      if (line != static_cast<int>(i % 1000)) ++wrong;
    }
  }
  stop = true;
  writer.join();
  EXPECT_EQ(wrong, 0);
  EXPECT_GT(answered, 0);
}

TEST(SegmentLines, MapsEachLineToTheSegmentItDrives) {
  const SegmentLines lines({12, 10, 11});
  EXPECT_EQ(lines.segments(), 3);
  EXPECT_EQ(lines.SegmentOf(12), 0);
  EXPECT_EQ(lines.SegmentOf(10), 1);
  EXPECT_EQ(lines.SegmentOf(11), 2);
  EXPECT_EQ(lines.SegmentOf(9), -1);   // a move between segments
  EXPECT_EQ(lines.SegmentOf(13), -1);  // beyond every segment's line
  EXPECT_EQ(lines.SegmentOf(JobLineTimeline::kNoLine), -1);
  // Two segments on one line: the later one wins; the count keeps both.
  const SegmentLines repeated({4, 4});
  EXPECT_EQ(repeated.segments(), 2);
  EXPECT_EQ(repeated.SegmentOf(4), 1);
  EXPECT_EQ(SegmentLines().SegmentOf(0), -1);
  EXPECT_THROW(SegmentLines({3, -1}), InvalidArgument);
  EXPECT_THROW(SegmentLines({SegmentLines::kMaxLine + 1}), InvalidArgument);
}

TEST(JobLineTimeline, SegmentAtATime) {
  JobLineTimeline timeline;
  const SegmentLines lines({10, 11});
  timeline.Push(0.0, 2);   // approach
  timeline.Push(1.0, 10);
  timeline.Push(2.0, 11);
  timeline.Push(3.0, JobLineTimeline::kNoLine);
  EXPECT_EQ(timeline.SegmentAt(0.5, lines), -1);
  EXPECT_EQ(timeline.SegmentAt(1.5, lines), 0);
  EXPECT_EQ(timeline.SegmentAt(2.5, lines), 1);
  EXPECT_EQ(timeline.SegmentAt(3.5, lines), -1);
}

}  // namespace
}  // namespace arcloop::daemon
