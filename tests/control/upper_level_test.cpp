// DesiredLateral on the camera's grid (camera.every_cycles > 1): the loop's steps between two
// measured ones are interpolated, not held (a staircase the feedforward amplifies: 16.6 mm mean
// path error on sim-50hz when held, 0.052 mm linear, 0.026 mm cubic).
#include "linetrack/control/upper_level.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace linetrack::control {
namespace {

double cubic(double step) {
  return 1e-3 + 2e-4 * step - 3e-6 * step * step + 1e-8 * step * step * step;
}

TEST(DesiredLateral, StepsBetweenTheCamerasGridFollowACubicClosely) {
  DesiredLateral d(5);
  d.reset_rt(0.0);
  for (std::int64_t s = 0; s <= 50; s += 5) {
    d.add_rt(s, cubic(static_cast<double>(s)), Fusion::kNewest);
  }
  // Inside (both outer neighbours measured): Catmull-Rom's tangents are central differences, so
  // a cubic is not reproduced exactly, but within the bound of its third-order term.
  double worst_inner = 0.0;
  for (std::int64_t s = 5; s < 45; ++s) {
    worst_inner = std::max(worst_inner, std::abs(d.get_rt(s) - cubic(static_cast<double>(s))));
  }
  EXPECT_LT(worst_inner, 2e-7);  // the cubic term's share only (a linear one: ~1e-5)
  // Measured steps come back as measured.
  EXPECT_DOUBLE_EQ(d.get_rt(25), cubic(25.0));
  // Between the last two (no outer neighbour): linear.
  EXPECT_NEAR(d.get_rt(47), 0.6 * cubic(45.0) + 0.4 * cubic(50.0), 1e-15);
  // Beyond the newest: along the slope of the newest two, per step.
  EXPECT_NEAR(d.get_rt(52), cubic(50.0) + 2.0 * (cubic(50.0) - cubic(45.0)) / 5.0, 1e-15);
}

TEST(DesiredLateral, StrideOneHoldsAGapAsBefore) {
  // The loop's own grid (stride 1): a step whose row failed keeps the last measured value (the
  // committed recording replays bit-exact on this).
  DesiredLateral d(1);
  d.reset_rt(0.0);
  d.add_rt(10, 1.0, Fusion::kNewest);
  d.add_rt(12, 3.0, Fusion::kNewest);
  EXPECT_EQ(d.get_rt(11), 1.0);
  EXPECT_EQ(d.get_rt(12), 3.0);
}

TEST(DesiredLateral, AWiderGapThanOneStrideIsHeld) {
  DesiredLateral d(5);
  d.reset_rt(0.0);
  d.add_rt(0, 1.0, Fusion::kNewest);
  d.add_rt(15, 4.0, Fusion::kNewest);  // the rows of 5 and 10 failed
  EXPECT_EQ(d.get_rt(7), 1.0);
}

}  // namespace
}  // namespace linetrack::control
