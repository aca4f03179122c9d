// Time scaling in the closed loop: a set speed the arm cannot hold on the shipped line's bends.
// The fixed profile at that speed is the peer: it runs into the joint limits (the setpoint
// limiter acts, the path error grows); the plan made from the seen line keeps within them.
#include <gtest/gtest.h>

#include <cstdio>

#include "linetrack/firmware/sim_job.hpp"

namespace linetrack::firmware {
namespace {

RunSummary fast_at(double speed, bool time_scaling) {
  const AppConfig c = load_app_config(
      std::string(LINETRACK_SOURCE_DIR) + "/config/sim-fast.yaml",
      {"cell.reference.speed_mps=" + std::to_string(speed),
       std::string("cell.reference.time_scaling=") + (time_scaling ? "true" : "false"),
       "cell.reference.min_bend_radius_m=0.14", "cell.reference.limit_fraction=0.8",
       "evaluation.window=motion"});
  const RunSummary s = run_sim(c, {});
  std::printf(
      "sim-fast at %.1f m/s, time scaling %s: %s, mean %.3f mm, max %.3f mm, %llu limited, "
      "traverse %.3f s, plan speed mean %.3f max %.3f m/s\n",
      speed, time_scaling ? "on" : "off", to_string(s.end), s.mean_path_error_mm,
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

}  // namespace
}  // namespace linetrack::firmware
