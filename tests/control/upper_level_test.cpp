// DesiredLateral on the camera's grid (camera.every_cycles > 1): the loop's steps between two
// measured ones are interpolated, not held (a staircase the feedforward amplifies: 16.6 mm mean
// path error on sim-50hz when held, 0.052 mm linear, 0.026 mm cubic).
#include "linetrack/control/upper_level.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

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
  // Beyond the newest (no parabola asked for): along the slope of the newest two, per step.
  EXPECT_NEAR(d.get_rt(52), cubic(50.0) + 2.0 * (cubic(50.0) - cubic(45.0)) / 5.0, 1e-15);
}

// Past the newest measured step on a bend (frames lost, or the far rows over a cover): the
// parabola through the newest 8 steps continues a bend exactly for as many steps as it spans,
// then straight on along its slope there; with fewer than 8 measured, along the newest two's
// slope.
TEST(DesiredLateral, PastTheNewestStepABendContinuesAlongItsParabola) {
  DesiredLateral d(1, 8);
  d.reset_rt(0.0);
  auto bend = [](double step) { return 1e-4 * step * step - 2e-3 * step + 0.01; };
  for (std::int64_t k = 0; k <= 20; ++k) {
    d.add_rt(k, bend(static_cast<double>(k)), Fusion::kNewest);
  }
  for (std::int64_t k = 21; k <= 28; ++k) {
    EXPECT_NEAR(d.get_rt(k), bend(static_cast<double>(k)), 1e-12) << k;
  }
  const double h = 28.0;
  const double slope = 2e-4 * h - 2e-3;
  EXPECT_NEAR(d.get_rt(40), bend(h) + slope * (40.0 - h), 1e-12);
  DesiredLateral few(1, 8);
  few.reset_rt(0.0);
  few.add_rt(9, 1.0, Fusion::kNewest);
  few.add_rt(10, 2.0, Fusion::kNewest);
  EXPECT_DOUBLE_EQ(few.get_rt(13), 5.0);
}

// Past the newest step when a step just before it was refused (a glint or a crossing cable in
// that row): the continuation takes the newest measured steps around the hole, never holds the
// newest value (that held a bend flat: 2.4 mm of path error after 3 frames lost at a crossing).
TEST(DesiredLateral, PastTheNewestStepARefusedStepBeforeItIsSkipped) {
  auto bend = [](double step) { return 1e-4 * step * step - 2e-3 * step + 0.01; };
  DesiredLateral d(1, 3);
  d.reset_rt(0.0);
  DesiredLateral slope(1);
  slope.reset_rt(0.0);
  for (std::int64_t k = 0; k <= 20; ++k) {
    if (k != 19) {
      d.add_rt(k, bend(static_cast<double>(k)), Fusion::kNewest);
      slope.add_rt(k, bend(static_cast<double>(k)), Fusion::kNewest);
    }
  }
  // The parabola through 17, 18 and 20 is the bend: exact for the 3 strides it spans.
  for (std::int64_t k = 21; k <= 23; ++k) {
    EXPECT_NEAR(d.get_rt(k), bend(static_cast<double>(k)), 1e-12) << k;
  }
  EXPECT_GT(std::abs(d.get_rt(23) - bend(20.0)), 1e-4);  // not held
  // Without a parabola: along the slope of 18 and 20.
  EXPECT_NEAR(slope.get_rt(22), bend(20.0) + 2.0 * (bend(20.0) - bend(18.0)) / 2.0, 1e-15);
  // More refused steps than the continuation skips: the newest two's slope, else held.
  DesiredLateral sparse(1, 3);
  sparse.reset_rt(0.0);
  sparse.add_rt(10, 1.0, Fusion::kNewest);
  sparse.add_rt(20, 3.0, Fusion::kNewest);
  EXPECT_DOUBLE_EQ(sparse.get_rt(22), 3.0);
  sparse.add_rt(17, 2.0, Fusion::kNewest);
  EXPECT_DOUBLE_EQ(sparse.get_rt(24), 3.0 + 4.0 * (1.0 / 3.0));
}

TEST(DesiredLateral, AHoleWithoutOuterNeighboursIsBridgedAlongTheChord) {
  // A step whose row failed, between two measured ones: on the chord (no slope measured beyond
  // either side), never held at the last value (a held value puts a step into the path).
  DesiredLateral d(1);
  d.reset_rt(0.0);
  d.add_rt(10, 1.0, Fusion::kNewest);
  d.add_rt(12, 3.0, Fusion::kNewest);
  EXPECT_DOUBLE_EQ(d.get_rt(11), 2.0);
  EXPECT_EQ(d.get_rt(12), 3.0);
  DesiredLateral wide(5);
  wide.reset_rt(0.0);
  wide.add_rt(0, 1.0, Fusion::kNewest);
  wide.add_rt(15, 4.0, Fusion::kNewest);  // the rows of 5 and 10 failed
  EXPECT_NEAR(wide.get_rt(7), 1.0 + 3.0 * 7.0 / 15.0, 1e-12);
}

// A covered stretch of the cable on a bend: the steps under it never measured, both sides
// measured with a step beyond each. The Hermite bridge through both sides' slopes stays within
// a small fraction of what holding the last value (the former behaviour) or the chord leaves.
TEST(DesiredLateral, ACoveredStretchOnABendIsBridgedByBothSidesSlopes) {
  DesiredLateral d(1);
  d.reset_rt(0.0);
  // A bend of 0.14 m radius sampled every 14 mm (0.7 m/s at 50 Hz): y = s^2 / (2 R).
  auto bend = [](double step) {
    const double s = 0.014 * (step - 9.5);  // the bend's apex under the cover: slopes +-0.2
    return s * s / (2.0 * 0.14);
  };
  for (int k = 0; k <= 20; ++k) {
    if (k < 8 || k > 11) {  // 8..11 covered (56 mm)
      d.add_rt(k, bend(k), Fusion::kNewest);
    }
  }
  double worst = 0.0;
  double worst_hold = 0.0;
  double worst_chord = 0.0;
  for (int k = 8; k <= 11; ++k) {
    worst = std::max(worst, std::abs(d.get_rt(k) - bend(k)));
    worst_hold = std::max(worst_hold, std::abs(bend(7) - bend(k)));
    const double w = (k - 7) / 5.0;
    worst_chord = std::max(worst_chord, std::abs((1 - w) * bend(7) + w * bend(12) - bend(k)));
  }
  std::printf("bridge over 56 mm of a 0.14 m bend: %.3f mm (held %.3f mm, chord %.3f mm)\n",
              1e3 * worst, 1e3 * worst_hold, 1e3 * worst_chord);
  // Second-order slopes on both sides: exact on a parabola (up to rounding).
  EXPECT_LT(worst, 1e-9);
  EXPECT_GT(worst_chord, 1e-3);
}

}  // namespace
}  // namespace linetrack::control
