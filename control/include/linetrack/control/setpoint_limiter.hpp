#pragma once
/// @file
/// Enforces joint position, velocity and acceleration limits on every setpoint.

#include "linetrack/control/types.hpp"

namespace linetrack::control {

/// What the limiter had to do to a setpoint (bit set per kind, any joint).
struct LimitReport {
  bool position = false;
  bool velocity = false;
  bool acceleration = false;
  bool non_finite = false;  ///< the target was NaN or infinite and was replaced by the last one
  [[nodiscard]] bool any() const noexcept {
    return position || velocity || acceleration || non_finite;
  }
};

/// Clamps a stream of position setpoints (one per period) so that the finite differences stay
/// within the limits and the joint can always brake before a position limit. As long as it is
/// fed from a state at rest (reset_rt), its output never violates any limit.
class SetpointLimiter {
 public:
  SetpointLimiter(const JointLimits& limits, double period_s);

  /// Start from rest at @p q (already inside the position limits). RT-safe.
  void reset_rt(const JointVector& q) noexcept;

  /// The robot held the last setpoint for one or more periods (missed slots): it is at that
  /// position with zero commanded velocity now. Until the joints move as wanted again, the
  /// acceleration bound scales every joint's velocity change by the same fraction
  /// (path-synchronous re-acceleration); likewise after resume_rt(). RT-safe.
  void robot_held_rt() noexcept;

  /// The robot's own setpoint generator moved on without us (e.g. CiA 402 drives extrapolating
  /// a missing setpoint): continue from its position @p q and velocity @p v, so the next output
  /// is within the limits from where the robot actually is. RT-safe.
  void resume_rt(const JointVector& q, const JointVector& v) noexcept;

  /// Limits @p target and returns the setpoint actually allowed. RT-safe.
  JointVector apply_rt(const JointVector& target, LimitReport& report) noexcept;

  [[nodiscard]] const JointVector& last() const noexcept { return last_; }

 private:
  JointLimits limits_;
  double period_s_;
  JointVector last_ = JointVector::Zero();
  JointVector previous_target_ = JointVector::Zero();
  JointVector velocity_ = JointVector::Zero();
  bool synchronous_ = false;  // re-accelerating after a hold: all joints by the same fraction
};

}  // namespace linetrack::control
