// Cycle::robot_silent_rt: steps the robot sent nothing for (an RSI packet that never came). The
// robot held through them; the plan must wait for it instead of running ahead, and the vision
// must not be declared lost for frames that could not come (their pose was unknown).
#include <gtest/gtest.h>

#include <cstdint>

#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/rt/cycle.hpp"

namespace linetrack::rt {
namespace {

/// The cell's robot and camera, silenced on request: no joint report, no frame (the simulated
/// cell cannot render a frame whose pose the robot never reported).
class Silencer final : public drivers::RobotInterface, public drivers::Camera {
 public:
  Silencer(drivers::RobotInterface& robot, drivers::Camera& camera)
      : robot_(robot), camera_(camera) {}
  bool silent = false;
  drivers::DriverStatus read_joints_rt(drivers::JointSample& sample) noexcept override {
    return silent ? drivers::DriverStatus::kNoData : robot_.read_joints_rt(sample);
  }
  drivers::DriverStatus send_setpoint_rt(const drivers::JointSetpoint& setpoint) noexcept override {
    return silent ? drivers::DriverStatus::kOk : robot_.send_setpoint_rt(setpoint);
  }
  drivers::DriverStatus try_take_frame_rt(drivers::FrameInfo& info) noexcept override {
    return silent ? drivers::DriverStatus::kNoData : camera_.try_take_frame_rt(info);
  }
  std::span<const std::uint8_t> row_rt(int row) noexcept override { return camera_.row_rt(row); }

 private:
  drivers::RobotInterface& robot_;
  drivers::Camera& camera_;
};

struct Outcome {
  bool vision_lost = false;
  std::int64_t step_after = -1;     // the plan's step in the first cycle after the silence
  double max_velocity_ratio = 0.0;  // of the command, to each joint's limit
};

/// 600 cycles on sim-fast, the robot silent for @p silent_cycles from cycle 300; @p tell: the
/// loop calls robot_silent_rt for each of them (as the RSI loop does).
Outcome run(std::int64_t silent_cycles, bool tell) {
  firmware::AppConfig c =
      firmware::load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-fast.yaml", {});
  CycleSetup setup = c.cycle;
  setup.feedforward = firmware::load_feedforward(c);
  const control::JointVector q0 = firmware::start_joints(c);
  drivers::sim::SimCell cell(c.sim, q0);
  Silencer silencer(cell.robot(), cell.camera());
  Cycle cycle(setup, CycleDrivers{silencer, silencer});
  const control::CalibrationParams params;
  cycle.start_rt(q0);
  Outcome out;
  control::JointVector last = q0;
  constexpr std::int64_t kFrom = 300;
  for (std::int64_t k = 0; k < 600; ++k) {
    silencer.silent = k >= kFrom && k < kFrom + silent_cycles;
    if (silencer.silent && tell) {
      cycle.robot_silent_rt();
    }
    const CycleRecord rec = cycle.step_rt(k, params);
    out.vision_lost = out.vision_lost || rec.vision_lost;
    if (k == kFrom + silent_cycles) {
      out.step_after = rec.step;
    }
    const double period_s = static_cast<double>(setup.period.count()) * 1e-9;
    out.max_velocity_ratio = std::max(
        out.max_velocity_ratio,
        ((rec.q_command - last).cwiseAbs().array() / period_s / setup.limits.velocity_max.array())
            .maxCoeff());
    last = rec.q_command;
    cell.advance_rt();
  }
  return out;
}

TEST(CycleSilence, StepsTheRobotSentNothingForPauseThePlanAndDoNotCountAgainstTheVision) {
  const Outcome told = run(12, true);
  EXPECT_FALSE(told.vision_lost);
  EXPECT_EQ(told.step_after, 300);  // the plan waited: the step after the silence is its next
  // The peer: the same silence untold runs the plan on and loses the vision after
  // max_missing_frames (5) steps, as the RSI loop did before.
  const Outcome untold = run(12, false);
  EXPECT_TRUE(untold.vision_lost);
  EXPECT_EQ(untold.step_after, 312);  // the plan ran on through the silence
}

TEST(CycleSilence, TheCommandStaysWithinTheVelocityLimitThroughAndAfterTheSilence) {
  const Outcome told = run(12, true);
  EXPECT_LE(told.max_velocity_ratio, 1.0 + 1e-9);
  EXPECT_GT(told.max_velocity_ratio, 0.05);  // it moved
}

}  // namespace
}  // namespace linetrack::rt
