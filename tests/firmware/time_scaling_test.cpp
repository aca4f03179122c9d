// Time scaling in the closed loop: a set speed the arm cannot hold on the shipped line's bends.
// The fixed profile at that speed is the peer: it runs into the joint limits (the setpoint
// limiter acts, the path error grows); the plan made from the seen line keeps within them.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "linetrack/firmware/sim_job.hpp"

namespace linetrack::firmware {
namespace {

RunSummary fast_at(double speed, bool time_scaling, double brake_fraction = 0.5) {
  const AppConfig c = load_app_config(
      std::string(LINETRACK_SOURCE_DIR) + "/config/sim-fast.yaml",
      {"cell.reference.speed_mps=" + std::to_string(speed),
       std::string("cell.reference.time_scaling=") + (time_scaling ? "true" : "false"),
       "cell.reference.min_bend_radius_m=0.14", "cell.reference.limit_fraction=0.8",
       "cell.reference.brake_fraction=" + std::to_string(brake_fraction),
       "evaluation.window=motion"});
  const RunSummary s = run_sim(c, {});
  std::printf(
      "sim-fast at %.1f m/s, time scaling %s, brake_fraction %.1f: %s, mean %.3f mm, max %.3f "
      "mm, %llu limited, traverse %.3f s, plan speed mean %.3f max %.3f m/s\n",
      speed, time_scaling ? "on" : "off", brake_fraction, to_string(s.end), s.mean_path_error_mm,
      s.max_path_error_mm, static_cast<unsigned long long>(s.setpoints_limited), s.traverse_s,
      s.mean_plan_speed_mps, s.max_plan_speed_mps);
  return s;
}

TEST(TimeScaling, ASetSpeedBeyondTheArmIsFlownWithinItsLimits) {
  const RunSummary fixed = fast_at(1.2, false);
  const RunSummary scaled = fast_at(1.2, true);
  // The peer: the fixed profile at 1.2 m/s leaves the limits to the limiter.
  EXPECT_GT(fixed.setpoints_limited, 50U);
  EXPECT_GT(fixed.max_path_error_mm, 5.0);
  // The plan: completed, no setpoint limited, the path error of a slow run.
  EXPECT_EQ(scaled.end, RunEnd::kCompleted);
  EXPECT_TRUE(scaled.end_at_rest);
  EXPECT_EQ(scaled.setpoints_limited, 0U);
  EXPECT_LT(scaled.max_path_error_mm, 0.5);
  ASSERT_TRUE(scaled.traverse_measured);
  EXPECT_LE(scaled.max_plan_speed_mps, 1.2 + 1e-9);
  EXPECT_EQ(scaled.sim.velocity_limit_violations + scaled.sim.acceleration_limit_violations +
                scaled.sim.position_limit_violations,
            0U);
}

// cell.reference.brake_fraction: the envelope braking harder for what lies ahead (bends, the
// unseen line, the path's end) lets the plan brake later: a shorter traverse, still within the
// limits (the emergency brake at accel_mps2 stays below the envelope).
TEST(TimeScaling, ALaterBrakeIsFasterAndStaysWithinTheLimits) {
  const RunSummary half = fast_at(1.6, true, 0.5);
  const RunSummary late = fast_at(1.6, true, 0.9);
  for (const RunSummary* s : {&half, &late}) {
    EXPECT_EQ(s->end, RunEnd::kCompleted);
    EXPECT_EQ(s->setpoints_limited, 0U);
    EXPECT_LT(s->max_path_error_mm, 0.5);
    ASSERT_TRUE(s->traverse_measured);
  }
  EXPECT_LT(late.traverse_s, half.traverse_s - 0.1);
}

/// The speed sweep's kink line (scripts/speed-sweep.py): straight at -12.5 degrees to the path
/// until x = 0.6 m, at +12.5 degrees after, knots 2 mm apart around the corner.
std::string kink_line() {
  const double t = std::tan(12.5 * M_PI / 180.0);
  std::vector<double> xs;
  xs.reserve(54);
  for (int i = 0; i < 16; ++i) {
    xs.push_back(-0.2 + 0.05 * i);
  }
  for (const double x : {0.56, 0.57, 0.58, 0.59, 0.594, 0.596, 0.598, 0.6, 0.602, 0.604, 0.606,
                         0.61, 0.62, 0.63, 0.64}) {
    xs.push_back(x);
  }
  for (int i = 0; i < 23; ++i) {
    xs.push_back(0.65 + 0.05 * i);
  }
  std::string line = "[";
  for (std::size_t i = 0; i < xs.size(); ++i) {
    const double x = xs[i];
    const double y = x < 0.6 ? -t * x : -t * 0.6 + t * (x - 0.6);
    char buf[64];
    std::snprintf(buf, sizeof buf, "%s[%g, %.6f]", i ? ", " : "", x, y);
    line += buf;
  }
  return line + "]";
}

RunSummary kink_at(const char* config, double speed, std::vector<std::string> extra) {
  std::vector<std::string> sets = {"cell.reference.speed_mps=" + std::to_string(speed),
                                   "cell.reference.time_scaling=true",
                                   "cell.reference.min_bend_radius_m=0.012",
                                   "evaluation.window=motion",
                                   "sim.line.points=" + kink_line(),
                                   "sim.line.crossings=[]",
                                   "sim.line.gaps_m=[]"};
  sets.insert(sets.end(), extra.begin(), extra.end());
  const AppConfig c =
      load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/" + config + ".yaml", sets);
  const RunSummary s = run_sim(c, {});
  std::printf(
      "%s, the 25-degree kink at a set %.1f m/s%s%s: %s, mean %.3f mm, max %.3f mm, %llu "
      "limited, traverse %.3f s\n",
      config, speed, extra.empty() ? "" : ", ", extra.empty() ? "" : extra[0].c_str(),
      to_string(s.end), s.mean_path_error_mm, s.max_path_error_mm,
      static_cast<unsigned long long>(s.setpoints_limited), s.traverse_s);
  return s;
}

// A line with a corner (a seam, a bent cable): the rows on the grid (vision.time_scaling_rows),
// the frame's local fit (control.smoothing_halfwidth_m) and the plan given the bend that fit
// makes of a 25-degree corner (11 mm) fly it within half a millimetre and within the limits. The
// peers: the frame's cubic alone rounds the corner by a millimetre; the rows at the plan's
// steps (a coarser grid: 4.5 mm with sim-fast's former 16 future taps) give the local fit too
// few points and the corner again.
TEST(TimeScaling, ACornerIsFlownWithinHalfAMillimetre) {
  for (const char* config : {"sim-fast", "sim-paper"}) {
    const RunSummary s = kink_at(config, 1.2, {});
    EXPECT_EQ(s.end, RunEnd::kCompleted) << config;
    EXPECT_EQ(s.setpoints_limited, 0U) << config;
    EXPECT_LT(s.max_path_error_mm, 0.5) << config;
  }
  const RunSummary cubic = kink_at("sim-fast", 1.2, {"control.smoothing_halfwidth_m=0"});
  EXPECT_GT(cubic.max_path_error_mm, 1.0);
  const RunSummary at_steps = kink_at("sim-fast", 1.2, {"vision.time_scaling_rows=0"});
  EXPECT_GT(at_steps.max_path_error_mm, 1.0);
}

}  // namespace
}  // namespace linetrack::firmware
