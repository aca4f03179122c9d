#pragma once
// A fake robot interface for the end-of-run tests: an ideal arm that is where its last setpoint
// was, and from a given setpoint on reports kFault (a real interface would quick-stop its
// drives then, e.g. the CiA 402 master). It checks every setpoint it is sent against the joint
// limits, after the fault as well, and notes what the loop sent after the fault.
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>

#include "linetrack/control/types.hpp"
#include "linetrack/drivers/robot_interface.hpp"

namespace linetrack::firmware::test {

class FaultingRobot final : public drivers::RobotInterface {
 public:
  /// @p fault_from: the setpoint (counted from 0) from which on the interface is in fault.
  /// @p wall_clock: stamp samples on CLOCK_MONOTONIC (run_realtime) instead of the virtual
  /// clock's setpoints x period (run_pass).
  FaultingRobot(const control::JointVector& q0, const control::JointLimits& limits,
                std::chrono::nanoseconds period, std::int64_t fault_from, bool wall_clock)
      : limits_(limits), period_(period), fault_from_(fault_from), wall_clock_(wall_clock) {
    for (std::size_t j = 0; j < drivers::kJoints; ++j) {
      q_[j] = q0[static_cast<Eigen::Index>(j)];
      v_[j] = 0.0;
    }
  }

  drivers::DriverStatus read_joints_rt(drivers::JointSample& sample) noexcept override {
    sample.stamp = stamp();
    // Whether the loop skipped a slot before this cycle: a gap between two reads of at most one
    // period is the next slot (a skip begins only after a cycle ran past the next slot's start);
    // a longer one may be a skipped slot, or only jitter or a late wake (a wake is late by any
    // amount before the cycle it begins overruns; CI saw one 16.4 ms late in the 20 ms loop).
    read_gap_ = !have_read_ || sample.stamp - last_read_ <= period_ ? Gap::kNext : Gap::kLong;
    last_read_ = sample.stamp;
    have_read_ = true;
    sample.position = q_;
    return faulted() ? drivers::DriverStatus::kFault : drivers::DriverStatus::kOk;
  }

  drivers::DriverStatus send_setpoint_rt(const drivers::JointSetpoint& setpoint) noexcept override {
    const bool fault = faulted();
    const double t = static_cast<double>(period_.count()) * 1e-9;
    // On the wall clock a slot can be skipped (an overrun): the arm held its setpoint meanwhile
    // and starts the next one from rest, as the loop's limiter assumes. A robot cannot tell from
    // its own clock (see read_joints_rt), so both are kept: the acceleration as if no slot was
    // ever skipped, the strict figure for a run without a skipped slot (the loop's summary says),
    // and one that after a gap of over a period takes the more favourable of the two.
    const Gap gap = wall_clock_ && setpoints > 0 ? read_gap_ : Gap::kNext;
    double ratio_moving = 0.0;
    double ratio_held = 0.0;
    double speed = 0.0;
    for (std::size_t j = 0; j < drivers::kJoints; ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      const double v = (setpoint.position[j] - q_[j]) / t;
      speed = std::max(speed, std::abs(v));
      max_velocity_ratio = std::max(max_velocity_ratio, std::abs(v) / limits_.velocity_max[i]);
      ratio_moving =
          std::max(ratio_moving, std::abs((v - v_[j]) / t) / limits_.acceleration_max[i]);
      ratio_held = std::max(ratio_held, std::abs(v / t) / limits_.acceleration_max[i]);
      v_[j] = v;
      q_[j] = setpoint.position[j];  // ideal: there by the next sample
    }
    max_acceleration_ratio = std::max(max_acceleration_ratio, ratio_moving);
    max_acceleration_ratio_if_skipped =
        std::max(max_acceleration_ratio_if_skipped,
                 gap == Gap::kNext ? ratio_moving : std::min(ratio_moving, ratio_held));
    if (fault) {
      ++setpoints_after_fault;
      last_speed_after_fault = speed;
    } else {
      speed_at_fault = speed;
    }
    ++setpoints;
    return fault ? drivers::DriverStatus::kFault : drivers::DriverStatus::kOk;
  }

  std::int64_t setpoints = 0;
  std::int64_t setpoints_after_fault = 0;
  double speed_at_fault = 0.0;          ///< of the last setpoint before the fault
  double last_speed_after_fault = 0.0;  ///< of the last setpoint the loop sent
  double max_velocity_ratio = 0.0;      ///< |v| / limit, largest over all setpoints and joints
  double max_acceleration_ratio = 0.0;  ///< as if the loop never skipped a slot
  /// As if the loop skipped a slot wherever the gap between two reads allows one.
  double max_acceleration_ratio_if_skipped = 0.0;

 private:
  [[nodiscard]] bool faulted() const noexcept { return setpoints >= fault_from_; }
  [[nodiscard]] std::chrono::nanoseconds stamp() const noexcept {
    if (!wall_clock_) {
      return setpoints * period_;
    }
    timespec ts{};
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return std::chrono::seconds(ts.tv_sec) + std::chrono::nanoseconds(ts.tv_nsec);
  }

  control::JointLimits limits_;
  std::chrono::nanoseconds period_;
  std::int64_t fault_from_;
  bool wall_clock_;
  drivers::JointArray q_{};
  drivers::JointArray v_{};
  enum class Gap : std::uint8_t { kNext, kLong };
  std::chrono::nanoseconds last_read_{0};
  bool have_read_ = false;
  Gap read_gap_ = Gap::kNext;
};

}  // namespace linetrack::firmware::test
