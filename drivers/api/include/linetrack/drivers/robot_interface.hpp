#pragma once
/// @file
/// The robot interface as the loop sees it: joint positions in, position setpoints out, once per
/// cycle. Implemented by the simulated cell, later by the CiA 402 master and by replay.

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>

namespace linetrack::drivers {

inline constexpr std::size_t kJoints = 6;
using JointArray = std::array<double, kJoints>;

/// Result of a driver call on the RT path.
enum class DriverStatus : std::uint8_t { kOk, kNoData, kFault };

/// Joint positions (rad) as the robot measured them, stamped on CLOCK_MONOTONIC.
/// The robot's own clock for a sample, where its protocol has one (RSI: the IPOC), and what
/// the driver made of it: JointSample::stamp is device_time mapped into CLOCK_MONOTONIC; the
/// raw pair goes into the recording, so the mapping can be checked (or redone) offline.
struct DeviceClockSample {
  std::int64_t device_time = -1;         ///< in the device's unit (RSI: IPOC, ms); -1: none
  std::chrono::nanoseconds received{0};  ///< the kernel's receive stamp on CLOCK_MONOTONIC
  double drift_ppm = 0.0;                ///< the mapping's drift estimate (0 until known)
};

struct JointSample {
  /// When the robot sampled its joints, on CLOCK_MONOTONIC (device clocks mapped into it).
  std::chrono::nanoseconds stamp{0};
  JointArray position{};
  /// The drives reported their setpoint generator's state (demand_*) this sample: where the
  /// setpoint they follow is now. Drivers whose robot reports no such state leave it false.
  bool has_demand = false;
  /// The drives ran periods without the loop's setpoint (a missed slot: their missing-setpoint
  /// reaction moved them on, extrapolating or braking): the next setpoint must continue from
  /// demand_*, not from the last setpoint sent.
  bool drives_moved_on = false;
  JointArray demand_position{};  ///< rad, valid with has_demand or drives_moved_on
  JointArray demand_velocity{};  ///< rad/s, valid with has_demand or drives_moved_on
  /// How far the drives moved on beyond the last setpoint sent, in periods of its velocity
  /// (extrapolated periods count 1, braking less): the plan time they advanced on their own.
  double moved_periods = 0.0;
  DeviceClockSample clock;
};

/// Commanded joint positions (rad) for the cycle that starts at @p stamp.
struct JointSetpoint {
  std::chrono::nanoseconds stamp{0};
  JointArray position{};
};

class RobotInterface {
 public:
  virtual ~RobotInterface() = default;
  /// The encoder sample of this cycle. RT-safe.
  virtual DriverStatus read_joints_rt(JointSample& sample) noexcept = 0;
  /// The setpoint of this cycle; at most one per cycle. RT-safe.
  virtual DriverStatus send_setpoint_rt(const JointSetpoint& setpoint) noexcept = 0;
};

}  // namespace linetrack::drivers
