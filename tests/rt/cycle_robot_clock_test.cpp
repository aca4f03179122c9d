// CycleSetup::frame_step_from_samples: a robot that clocks the loop (KUKA RSI) keeps its own
// clock, which drifts against CLOCK_MONOTONIC; joint samples are stamped with it (the IPOC
// mapped) and a trigger that follows the robot's grid fires on it. A frame's step found on the
// run's nominal grid then slips by a step once the drift reaches half a period; found against
// the newest joint sample, it stays the pulse's own.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdint>

#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/rt/cycle.hpp"

namespace linetrack::rt {
namespace {

/// The cell's robot and camera on a robot clock running @p drift fast: sample k stamped at
/// epoch + k x period x (1 + drift), the frame of slot n at its pulse on that grid plus
/// @p offset.
class DriftingClock final : public drivers::RobotInterface, public drivers::Camera {
 public:
  DriftingClock(drivers::RobotInterface& robot, drivers::Camera& camera,
                std::chrono::nanoseconds period, double drift, std::chrono::nanoseconds offset)
      : robot_(robot), camera_(camera), period_(period), drift_(drift), offset_(offset) {}
  [[nodiscard]] std::chrono::nanoseconds at(std::int64_t n) const {
    const auto nominal = static_cast<double>((n * period_).count());
    return std::chrono::nanoseconds(std::llround(nominal * (1.0 + drift_)));
  }
  drivers::DriverStatus read_joints_rt(drivers::JointSample& sample) noexcept override {
    const drivers::DriverStatus s = robot_.read_joints_rt(sample);
    sample.stamp = at(tick_++);
    return s;
  }
  drivers::DriverStatus send_setpoint_rt(const drivers::JointSetpoint& setpoint) noexcept override {
    return robot_.send_setpoint_rt(setpoint);
  }
  drivers::DriverStatus try_take_frame_rt(drivers::FrameInfo& info) noexcept override {
    const drivers::DriverStatus s = camera_.try_take_frame_rt(info);
    info.trigger_stamp = at(static_cast<std::int64_t>(info.frame_id)) + offset_;
    return s;
  }
  std::span<const std::uint8_t> row_rt(int row) noexcept override { return camera_.row_rt(row); }

 private:
  drivers::RobotInterface& robot_;
  drivers::Camera& camera_;
  std::chrono::nanoseconds period_;
  double drift_;
  std::chrono::nanoseconds offset_;
  std::int64_t tick_ = 0;
};

/// Frames (of 300 cycles on sim-fast) taken for another step than their pulse's slot.
std::int64_t misassigned(bool from_samples, double drift) {
  firmware::AppConfig c =
      firmware::load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-fast.yaml", {});
  CycleSetup setup = c.cycle;
  setup.feedforward = firmware::load_feedforward(c);
  setup.frame_step_from_samples = from_samples;
  const control::JointVector q0 = firmware::start_joints(c);
  drivers::sim::SimCell cell(c.sim, q0);
  DriftingClock clock(cell.robot(), cell.camera(), setup.period, drift,
                      std::chrono::microseconds(300));
  Cycle cycle(setup, CycleDrivers{clock, clock});
  const control::CalibrationParams params;
  cycle.start_rt(q0);
  std::int64_t wrong = 0;
  std::int64_t frames = 0;
  for (std::int64_t k = 0; k < 300; ++k) {
    const CycleRecord rec = cycle.step_rt(k, params);
    if (rec.frame) {
      ++frames;
      wrong += rec.frame_step != static_cast<std::int64_t>(rec.frame_id) ? 1 : 0;
    }
    cell.advance_rt();
  }
  EXPECT_GT(frames, 250);
  return wrong;
}

TEST(CycleRobotClock, AFramesStepFoundAgainstTheJointSamplesStaysItsPulsesSlotUnderDrift) {
  // 0.5 %: the grids part by half a period within 100 cycles (a real controller's 100 ppm
  // takes minutes; the same arithmetic).
  EXPECT_EQ(misassigned(true, 0.005), 0);
  // The peer: on the nominal grid the frames slip by a step, then two.
  EXPECT_GT(misassigned(false, 0.005), 100);
  // Without drift both are the same.
  EXPECT_EQ(misassigned(false, 0.0), 0);
}

}  // namespace
}  // namespace linetrack::rt
