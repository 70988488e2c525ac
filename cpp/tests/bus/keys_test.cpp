#include "arcloop/bus/keys.h"

#include <gtest/gtest.h>

#include "arcloop/util/throw.h"

namespace arcloop {
namespace {

// The key texts are the protocol between the daemon, the supervisor and the twin (README
// "Zenoh keys"): a change here is a protocol change, so each one is spelled out.
TEST(Keys, EveryKeyOfTheCell) {
  const Keys k("cellA");
  EXPECT_EQ(k.cell(), "cellA");
  EXPECT_EQ(k.Root(), "arcloop/cellA");
  EXPECT_EQ(k.Alive("x"), "arcloop/cellA/alive/x");
  EXPECT_EQ(k.DaemonAlive(), "arcloop/cellA/alive/daemon");
  EXPECT_EQ(k.SupervisorAlive(), "arcloop/cellA/alive/supervisor");
  EXPECT_EQ(k.TwinAlive(), "arcloop/cellA/alive/twin");
  EXPECT_EQ(k.DaemonStatus(), "arcloop/cellA/daemon/status");
  EXPECT_EQ(k.DaemonStats(), "arcloop/cellA/daemon/stats");
  EXPECT_EQ(k.DaemonLayer(), "arcloop/cellA/daemon/layer");
  EXPECT_EQ(k.RobotState(), "arcloop/cellA/robot/state");
  EXPECT_EQ(k.CameraFrame(), "arcloop/cellA/camera/frame");
  EXPECT_EQ(k.FlameObservation(), "arcloop/cellA/flame/observation");
  EXPECT_EQ(k.LayerHeights(7), "arcloop/cellA/layer/7/heights");
  EXPECT_EQ(k.LayerHeightsAll(), "arcloop/cellA/layer/*/heights");
  EXPECT_EQ(k.SpeedPlan(), "arcloop/cellA/speed/plan");
  EXPECT_EQ(k.BuildStatus(), "arcloop/cellA/build/status");
  EXPECT_EQ(k.TwinState(), "arcloop/cellA/twin/state");
  EXPECT_EQ(k.TwinStatus(), "arcloop/cellA/twin/status");
}

TEST(Keys, LayerOfHeightsKeyInvertsLayerHeights) {
  const Keys k("c-1");
  for (int n : {0, 1, 42, 2147483647}) {
    ASSERT_TRUE(k.LayerOfHeightsKey(k.LayerHeights(n)).has_value()) << n;
    EXPECT_EQ(*k.LayerOfHeightsKey(k.LayerHeights(n)), n);
  }
  // Anything that LayerHeights does not write is not a heights key.
  for (const char* bad : {"arcloop/c-1/layer//heights", "arcloop/c-1/layer/*/heights", "arcloop/c-1/layer/x/heights",
                          "arcloop/c-1/layer/-1/heights", "arcloop/c-1/layer/3/heights/x",
                          "arcloop/c-1/layer/3/height", "arcloop/other/layer/3/heights", "arcloop/c-1/layer/3",
                          "arcloop/c-1/layer/2147483648/heights", "arcloop/c-1/layer/1/2/heights", ""}) {
    EXPECT_FALSE(k.LayerOfHeightsKey(bad).has_value()) << bad;
  }
}

TEST(Keys, CellNameIsOneKeyChunk) {
  EXPECT_NO_THROW(Keys("Cell_2-b"));
  for (const char* bad : {"", "a/b", "a*", "a b", "a$", "**"}) EXPECT_THROW(Keys{bad}, InvalidArgument) << bad;
}

TEST(Keys, EqualByCell) {
  EXPECT_EQ(Keys("a"), Keys("a"));
  EXPECT_NE(Keys("a"), Keys("b"));
}

}  // namespace
}  // namespace arcloop
