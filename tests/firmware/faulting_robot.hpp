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
    // The slot of the loop's grid this cycle belongs to: the read comes right after the wake,
    // so only the wake-up latency's variation (not the cycle's compute time) blurs it.
    if (first_read_.count() == 0) {
      first_read_ = sample.stamp;
    }
    read_slot_ = (sample.stamp - first_read_ + period_ / 2) / period_;
    sample.position = q_;
    return faulted() ? drivers::DriverStatus::kFault : drivers::DriverStatus::kOk;
  }

  drivers::DriverStatus send_setpoint_rt(const drivers::JointSetpoint& setpoint) noexcept override {
    const bool fault = faulted();
    const double t = static_cast<double>(period_.count()) * 1e-9;
    // On the wall clock a slot can be skipped (an overrun): the arm held its setpoint meanwhile
    // and starts the next one from rest, as the loop's limiter assumes. Judged by the slots of
    // the reads, not by when the setpoints arrive (a late cycle is not a skipped one).
    if (wall_clock_ && setpoints > 0 && read_slot_ - sent_slot_ > 1) {
      v_.fill(0.0);
      ++held;
    }
    sent_slot_ = read_slot_;
    double speed = 0.0;
    for (std::size_t j = 0; j < drivers::kJoints; ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      const double v = (setpoint.position[j] - q_[j]) / t;
      const double a = (v - v_[j]) / t;
      speed = std::max(speed, std::abs(v));
      max_velocity_ratio = std::max(max_velocity_ratio, std::abs(v) / limits_.velocity_max[i]);
      max_acceleration_ratio =
          std::max(max_acceleration_ratio, std::abs(a) / limits_.acceleration_max[i]);
      v_[j] = v;
      q_[j] = setpoint.position[j];  // ideal: there by the next sample
    }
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
  std::int64_t held = 0;  ///< setpoints after a skipped slot (wall clock)
  std::int64_t setpoints_after_fault = 0;
  double speed_at_fault = 0.0;          ///< of the last setpoint before the fault
  double last_speed_after_fault = 0.0;  ///< of the last setpoint the loop sent
  double max_velocity_ratio = 0.0;      ///< |v| / limit, largest over all setpoints and joints
  double max_acceleration_ratio = 0.0;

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
  std::chrono::nanoseconds first_read_{0};
  std::int64_t read_slot_ = 0;
  std::int64_t sent_slot_ = 0;
};

}  // namespace linetrack::firmware::test
