#include "linetrack/control/setpoint_limiter.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <iostream>
#include <random>

#include "../property_count.hpp"

namespace linetrack::control {
namespace {

JointLimits limits() {
  JointLimits l;
  l.position_min = JointVector::Constant(-1.0);
  l.position_max = JointVector::Constant(1.0);
  l.velocity_max = JointVector::Constant(2.0);
  l.acceleration_max = JointVector::Constant(10.0);
  return l;
}

TEST(SetpointLimiter, FeasibleTargetsPassUnchanged) {
  SetpointLimiter lim(limits(), 0.01);
  lim.reset_rt(JointVector::Zero());
  for (int k = 1; k < 200; ++k) {
    const double t = k * 0.01;
    const JointVector target = JointVector::Constant(0.3 * (1.0 - std::cos(t)));  // starts at rest
    LimitReport r;
    const JointVector out = lim.apply_rt(target, r);
    EXPECT_FALSE(r.any()) << "k=" << k;
    EXPECT_NEAR((out - target).norm(), 0.0, 1e-12);
  }
}

// Property: whatever the targets (jumps, noise, outside the range), the output respects position,
// velocity and acceleration limits.
TEST(SetpointLimiter, RandomTargetsNeverBreakLimits) {
  const double t = 0.004;
  const JointLimits l = limits();
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  const std::size_t runs = tests::property_count(50);
  for (std::size_t run = 0; run < runs; ++run) {
    SetpointLimiter lim(l, t);
    JointVector prev = JointVector::Zero();
    JointVector v_prev = JointVector::Zero();
    lim.reset_rt(prev);
    for (int k = 0; k < 2000; ++k) {
      JointVector target;
      for (int j = 0; j < 6; ++j) {
        target[j] = (k / 100) % 2 == 0 ? u(rng) : 0.9 * std::sin(k * 0.05 * (j + 1));
      }
      LimitReport r;
      const JointVector out = lim.apply_rt(target, r);
      const JointVector v = (out - prev) / t;
      for (int j = 0; j < 6; ++j) {
        ASSERT_GE(out[j], l.position_min[j] - 1e-12);
        ASSERT_LE(out[j], l.position_max[j] + 1e-12);
        ASSERT_LE(std::abs(v[j]), l.velocity_max[j] + 1e-9);
        ASSERT_LE(std::abs(v[j] - v_prev[j]) / t, l.acceleration_max[j] * (1 + 1e-9));
      }
      prev = out;
      v_prev = v;
    }
  }
}

// Property: after the robot moved on by itself (e.g. drives extrapolating a missing setpoint),
// resume_rt from its reported state makes every later output a motion within the limits from
// that state, whatever the targets (a plan left behind, jumps).
TEST(SetpointLimiter, ResumingFromTheRobotsOwnStateNeverBreaksLimits) {
  const double t = 0.004;
  const JointLimits l = limits();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const std::size_t runs = tests::property_count(50);
  for (std::size_t run = 0; run < runs; ++run) {
    SetpointLimiter lim(l, t);
    lim.reset_rt(JointVector::Zero());
    JointVector prev = JointVector::Zero();
    JointVector v_prev = JointVector::Zero();
    for (int k = 0; k < 2000; ++k) {
      if (k % 150 == 75) {
        // A state the robot can brake from inside the range: |v| <= vmax, stop distance inside.
        JointVector q;
        JointVector v;
        for (int j = 0; j < 6; ++j) {
          v[j] = 0.9 * l.velocity_max[j] * u(rng);
          const double stop = v[j] * std::abs(v[j]) / (2.0 * l.acceleration_max[j]);
          q[j] = std::clamp(0.8 * u(rng), -0.95 - std::min(stop, 0.0), 0.95 - std::max(stop, 0.0));
        }
        lim.resume_rt(q, v);
        prev = q;
        v_prev = v;
      }
      JointVector target;
      for (int j = 0; j < 6; ++j) {
        target[j] = 0.9 * std::sin(k * 0.01 * (j + 1));
      }
      LimitReport r;
      const JointVector out = lim.apply_rt(target, r);
      const JointVector v = (out - prev) / t;
      for (int j = 0; j < 6; ++j) {
        ASSERT_GE(out[j], l.position_min[j] - 1e-12) << run << " " << k;
        ASSERT_LE(out[j], l.position_max[j] + 1e-12) << run << " " << k;
        ASSERT_LE(std::abs(v[j]), l.velocity_max[j] + 1e-9) << run << " " << k;
        ASSERT_LE(std::abs(v[j] - v_prev[j]) / t, l.acceleration_max[j] * (1 + 1e-9))
            << run << " " << k;
      }
      prev = out;
      v_prev = v;
    }
  }
}

// After a hold at speed the arm must re-accelerate within the limits and so falls behind the
// plan; it must fall behind *along* the path, not bend away from it joint by joint. A straight
// line in joint space at different joint speeds: the output stays on it.
TEST(SetpointLimiter, AfterAHoldAtSpeedTheArmReacceleratesAlongThePath) {
  const double t = 0.004;
  const JointLimits l = limits();
  JointVector dir;
  dir << 1.0, 0.2, -0.6, 0.05, 0.0, 0.7;  // rad/s: catching up needs speed below vmax
  const JointVector q0 = -0.5 * dir;      // rad: the line stays well inside the range
  SetpointLimiter lim(l, t);
  lim.reset_rt(q0);
  double worst_off = 0.0;  // distance from the line, rad
  double worst_lag = 0.0;  // along it, rad
  for (int k = 1; k < 240; ++k) {
    // Ramp up over 100 steps, then constant speed (within the limits: tracked exactly).
    const double s = k < 100 ? 0.5 * k * k * t * t / (100 * t) : (k - 50) * t;
    if (k == 150) {
      lim.robot_held_rt();  // one period at rest, the plan went on
      continue;
    }
    LimitReport r;
    const JointVector out = lim.apply_rt(q0 + s * dir, r);
    const JointVector d = out - q0;
    const double along = d.dot(dir) / dir.squaredNorm();
    worst_off = std::max(worst_off, (d - along * dir).norm());
    worst_lag = std::max(worst_lag, (s - along) * dir.norm());
  }
  std::cout << "after the hold: behind by up to " << worst_lag << " rad, off the line by up to "
            << worst_off << " rad\n";
  EXPECT_GT(worst_lag, 0.01);  // it did have to catch up
  EXPECT_LT(worst_off, 0.02 * worst_lag);
}

TEST(SetpointLimiter, NonFiniteTargetsNeverReachTheRobot) {
  SetpointLimiter lim(limits(), 0.01);
  lim.reset_rt(JointVector::Constant(0.1));
  JointVector target = JointVector::Constant(0.1);
  target[2] = std::numeric_limits<double>::quiet_NaN();
  target[4] = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 5; ++k) {
    LimitReport r;
    const JointVector out = lim.apply_rt(target, r);
    EXPECT_TRUE(out.allFinite());
    EXPECT_TRUE(r.non_finite);
    EXPECT_NEAR((out - JointVector::Constant(0.1)).norm(), 0.0, 1e-12);
  }
  LimitReport r;
  EXPECT_TRUE(lim.apply_rt(JointVector::Constant(0.1001), r).allFinite());
  EXPECT_FALSE(r.non_finite);
}

TEST(SetpointLimiter, ConvergesToAStepWithoutChatter) {
  const double t = 0.004;
  SetpointLimiter lim(limits(), t);
  lim.reset_rt(JointVector::Zero());
  const JointVector target = JointVector::Constant(0.5);
  JointVector out;
  int sign_changes = 0;
  double prev_v = 0.0;
  JointVector prev = JointVector::Zero();
  for (int k = 0; k < 1000; ++k) {
    LimitReport r;
    out = lim.apply_rt(target, r);
    const double v = (out[0] - prev[0]) / t;
    if (std::abs(v) > 1e-9 && std::abs(prev_v) > 1e-9 && (v > 0) != (prev_v > 0)) {
      ++sign_changes;
    }
    prev_v = v;
    prev = out;
  }
  EXPECT_NEAR(out[0], 0.5, 1e-9);
  EXPECT_LE(sign_changes, 1) << "the limiter oscillated around the target";
}

}  // namespace
}  // namespace linetrack::control
