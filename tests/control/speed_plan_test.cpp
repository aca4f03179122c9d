// The time-scaling plan against envelopes given directly: within its jerk, acceleration and set
// speed, never above the envelope, committed steps never moved, at rest at the path's end.
// Seeded property test: LINETRACK_PLAN_CASES envelopes (default 40; CI may ask for more).
#include "linetrack/control/speed_plan.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <random>
#include <vector>

namespace linetrack::control {
namespace {

constexpr std::chrono::nanoseconds kPeriod{4'000'000};

SpeedPlanConfig config() {
  SpeedPlanConfig c;
  c.start_m = 0.0;
  c.end_m = 1.0;
  c.speed_mps = 1.6;
  c.accel_mps2 = 3.0;
  c.jerk_mps3 = 30.0;
  c.start_delay_s = 0.1;
  c.commit_steps = 17;
  c.spacing_m = 0.025;
  return c;
}

struct PlanRun {
  std::vector<PlanState> states;  // per step, as committed
  std::int64_t ended = -1;
};

/// Runs the plan to its end under @p limits (over the whole path: seen at once, the unseen
/// line's speed beyond it).
PlanRun run(const SpeedPlanConfig& c, const std::vector<double>& limits, double unseen) {
  SpeedEnvelope e;
  e.assign_rt(c, c.start_m, limits, unseen);
  SpeedPlan plan(c, kPeriod);
  PlanRun r;
  for (std::int64_t k = 0; k < 20000 && (plan.ended_at() < 0 || k <= plan.ended_at()); ++k) {
    plan.advance_rt(k, e);
    r.states.push_back(plan.state_rt(k));
  }
  r.ended = plan.ended_at();
  return r;
}

double envelope_at(const SpeedPlanConfig& c, const std::vector<double>& limits, double unseen,
                   double along) {
  SpeedEnvelope e;
  e.assign_rt(c, c.start_m, limits, unseen);
  return e.at_rt(along);
}

void expect_within_limits(const SpeedPlanConfig& c, const PlanRun& r,
                          const std::vector<double>& lim, double unseen) {
  const double t = static_cast<double>(kPeriod.count()) * 1e-9;
  SpeedEnvelope e;
  e.assign_rt(c, c.start_m, lim, unseen);
  for (std::size_t k = 1; k < r.states.size(); ++k) {
    const PlanState& a = r.states[k - 1];
    const PlanState& b = r.states[k];
    ASSERT_GE(b.along, a.along - 1e-12) << "step " << k;
    ASSERT_LE(b.speed, c.speed_mps + 1e-9) << "step " << k;
    ASSERT_LE(std::abs(b.accel), c.accel_mps2 + 1e-9) << "step " << k;
    // The jerk limit, except where the plan comes to rest (its acceleration set to zero).
    if (b.speed > 0.0) {
      ASSERT_LE(std::abs(b.accel - a.accel), c.jerk_mps3 * t + 1e-9) << "step " << k;
    }
    ASSERT_LE(b.speed, e.at_rt(b.along) + 1e-6) << "step " << k << " at " << b.along << " m";
  }
}

TEST(SpeedPlan, OnAFreePathItReachesTheSetSpeedAndStopsAtTheEnd) {
  SpeedPlanConfig c = config();
  c.end_m = 3.0;  // long enough to reach 1.6 m/s (braking to the end at half the acceleration)
  c.spacing_m = 0.1;
  const std::vector<double> free(40, 10.0);
  const PlanRun r = run(c, free, 10.0);
  ASSERT_GE(r.ended, 0);
  expect_within_limits(c, r, free, 10.0);
  double top = 0.0;
  for (const PlanState& s : r.states) {
    top = std::max(top, s.speed);
  }
  EXPECT_GT(top, 0.99 * c.speed_mps);
  EXPECT_DOUBLE_EQ(r.states.back().along, c.end_m);
  EXPECT_EQ(r.states.back().speed, 0.0);
  // It stood still for the start delay.
  EXPECT_EQ(r.states[20].along, c.start_m);
}

TEST(SpeedPlan, ItSlowsBeforeASlowZoneAndNeverExceedsIt) {
  const SpeedPlanConfig c = config();
  std::vector<double> lim(41, 10.0);
  for (std::size_t k = 18; k <= 22; ++k) {
    lim[k] = 0.4;  // 0.45 .. 0.55 m
  }
  const PlanRun r = run(c, lim, 10.0);
  ASSERT_GE(r.ended, 0);
  expect_within_limits(c, r, lim, 10.0);
  double fastest_before = 0.0;
  for (const PlanState& s : r.states) {
    if (s.along >= 0.45 && s.along <= 0.55) {
      EXPECT_LE(s.speed, 0.4 + 1e-6) << s.along;
    }
    if (s.along < 0.3) {
      fastest_before = std::max(fastest_before, s.speed);
    }
  }
  // It does not creep everywhere: before the zone it gets to three quarters of what braking for
  // the zone allows (measured 0.93 of 1.11 m/s: from rest it cannot follow the envelope's rise,
  // and it must ramp its acceleration down at the jerk limit before braking).
  double allowed = 0.0;
  for (double a = 0.0; a < 0.3; a += 0.01) {
    allowed = std::max(allowed, envelope_at(c, lim, 10.0, a));
  }
  EXPECT_GT(fastest_before, 0.75 * allowed);
  EXPECT_LT(allowed, c.speed_mps);
}

TEST(SpeedPlan, BeyondTheSeenLineItKeepsToTheUnseenSpeed) {
  const SpeedPlanConfig c = config();
  const std::vector<double> seen(8, 10.0);  // 0 .. 0.175 m
  const PlanRun r = run(c, seen, 0.5);
  expect_within_limits(c, r, seen, 0.5);
  for (const PlanState& s : r.states) {
    if (s.along > 0.175) {
      EXPECT_LE(s.speed, 0.5 + 1e-6);
    }
  }
  EXPECT_NEAR(envelope_at(c, seen, 0.5, 0.5), 0.5, 1e-12);
}

// A committed step is never moved, whatever the envelope does later (the feedforward already
// acts on it), and the steps after it follow from it.
TEST(SpeedPlan, CommittedStepsNeverMove) {
  SpeedPlanConfig c = config();
  SpeedPlan plan(c, kPeriod);
  SpeedEnvelope fast;
  fast.assign_rt(c, 0.0, std::vector<double>(40, 10.0), 10.0);
  SpeedEnvelope slow;
  slow.assign_rt(c, 0.0, std::vector<double>(40, 0.3), 0.3);
  std::vector<double> committed;
  for (std::int64_t k = 0; k < 150; ++k) {
    plan.advance_rt(k, fast);
  }
  for (std::int64_t l = 0; l <= plan.committed_step(); ++l) {
    committed.push_back(plan.along_rt(l));
  }
  const std::int64_t before = plan.committed_step();
  EXPECT_EQ(before, 149 + static_cast<std::int64_t>(c.commit_steps) - 1);
  for (std::int64_t k = 150; k < 400; ++k) {
    plan.advance_rt(k, slow);
  }
  for (std::int64_t l = before - 100; l <= before; ++l) {
    EXPECT_EQ(plan.along_rt(l), committed[static_cast<std::size_t>(l)]) << "step " << l;
  }
  // Above the slow envelope when it came, the plan brakes as hard as its limits allow.
  EXPECT_LT(plan.state_rt(plan.committed_step()).speed, plan.state_rt(before).speed);
}

TEST(SpeedPlan, RandomEnvelopesAreRespected) {
  const char* env = std::getenv("LINETRACK_PLAN_CASES");
  const int cases = env != nullptr ? std::atoi(env) : 40;
  std::mt19937 rng(20261224);
  std::uniform_real_distribution<double> speed(0.05, 2.5);
  std::uniform_int_distribution<int> count(3, static_cast<int>(SpeedEnvelope::kMaxPoints));
  for (int n = 0; n < cases; ++n) {
    SpeedPlanConfig c = config();
    c.speed_mps = speed(rng);
    c.accel_mps2 = 1.0 + speed(rng) * 3.0;
    c.jerk_mps3 = 10.0 + speed(rng) * 60.0;
    std::vector<double> lim(static_cast<std::size_t>(count(rng)));
    for (double& v : lim) {
      v = speed(rng);
    }
    const double unseen = speed(rng);
    SCOPED_TRACE("case " + std::to_string(n));
    const PlanRun r = run(c, lim, unseen);
    expect_within_limits(c, r, lim, unseen);
    EXPECT_GE(r.ended, 0);
  }
}

}  // namespace
}  // namespace linetrack::control
