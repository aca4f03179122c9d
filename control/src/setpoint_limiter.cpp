#include "linetrack/control/setpoint_limiter.hpp"

#include <algorithm>
#include <array>
#include <cmath>

namespace linetrack::control {

SetpointLimiter::SetpointLimiter(const JointLimits& limits, double period_s)
    : limits_(limits), period_s_(period_s) {}

void SetpointLimiter::reset_rt(const JointVector& q) noexcept {
  last_ = q;
  previous_target_ = q;
  velocity_.setZero();
}

void SetpointLimiter::robot_held_rt() noexcept {
  velocity_.setZero();
  previous_target_ = last_;
  synchronous_ = true;
}

void SetpointLimiter::resume_rt(const JointVector& q, const JointVector& v) noexcept {
  last_ = q;
  previous_target_ = q;
  velocity_ = v;
  synchronous_ = true;
}

JointVector SetpointLimiter::apply_rt(const JointVector& target_in, LimitReport& report) noexcept {
  const double t = period_s_;
  constexpr auto kN = static_cast<Eigen::Index>(kJoints);
  // A non-finite target (NaN from upstream) must never reach the robot: hold the last target.
  const bool finite = target_in.allFinite();
  report.non_finite = report.non_finite || !finite;
  const JointVector target = finite ? target_in : previous_target_;

  // Closing a lag left by earlier limiting: each joint no faster than a braking profile allows
  // (from that speed it still stops within its lag). Synchronous (after a hold, below), all
  // joints close it at the same rate c (1/s), the slowest joint's: a lag along the path stays so.
  double c = 1.0 / t;
  if (synchronous_) {
    for (Eigen::Index i = 0; i < kN; ++i) {
      const double lag = std::abs(previous_target_[i] - last_[i]);
      if (lag > 0.0) {
        c = std::min(c, std::sqrt(limits_.acceleration_max[i] / lag));
      }
    }
  }
  // Pass 1, per joint: the velocity wanted (follow the target's own velocity and close the lag:
  // chasing the target position directly would overshoot and chatter between the acceleration
  // bounds) and the velocity bounds: vmax, and the highest speed from which the joint still stops
  // before a position limit with deceleration a, counting the distance covered in this step:
  // v*t + v^2/(2a) <= distance.
  JointVector wanted;
  JointVector lo;
  JointVector hi;
  for (Eigen::Index i = 0; i < kN; ++i) {
    const double a = limits_.acceleration_max[i];
    const double vmax = limits_.velocity_max[i];
    const double lag = previous_target_[i] - last_[i];
    const double catch_up = synchronous_
                                ? c * std::abs(lag)
                                : std::min(std::abs(lag) / t, std::sqrt(a * std::abs(lag)));
    wanted[i] = (target[i] - previous_target_[i]) / t + std::copysign(catch_up, lag);
    const double room_up = std::max(0.0, limits_.position_max[i] - last_[i]);
    const double room_down = std::max(0.0, last_[i] - limits_.position_min[i]);
    hi[i] = std::min(vmax, -a * t + std::sqrt(a * a * t * t + 2.0 * a * room_up));
    lo[i] = std::max(-vmax, -(-a * t + std::sqrt(a * a * t * t + 2.0 * a * room_down)));
  }
  // Synchronous: after the robot held or moved on without us, until the joints move as wanted
  // again, the wanted velocities are scaled by one factor g to their bounds and change by one
  // fraction f of the way from the last ones, so the joints keep the direction of the wanted
  // motion: the re-acceleration lags along the path instead of bending away from it joint by
  // joint. In ordinary tracking each joint is limited on its own, which follows tight bends more
  // closely. A joint whose last velocity lies outside its bounds (it must brake towards a position
  // limit) is limited on its own in both.
  std::array<bool, kJoints> together{};
  double g = 1.0;
  double f = 1.0;
  if (synchronous_) {
    for (Eigen::Index i = 0; i < kN; ++i) {
      const auto k = static_cast<std::size_t>(i);
      together[k] = velocity_[i] >= lo[i] && velocity_[i] <= hi[i];  // 0 within too, so g works
      if (together[k] && wanted[i] > hi[i]) {
        g = std::min(g, hi[i] / wanted[i]);
      } else if (together[k] && wanted[i] < lo[i]) {
        g = std::min(g, lo[i] / wanted[i]);
      }
    }
  }
  for (Eigen::Index i = 0; i < kN; ++i) {
    double v = together[static_cast<std::size_t>(i)] ? g * wanted[i] : wanted[i];
    if (v > hi[i]) {
      v = hi[i];
    } else if (v < lo[i]) {
      v = lo[i];
    }
    if (wanted[i] > hi[i] || wanted[i] < lo[i]) {
      const bool at_vmax = std::abs(wanted[i] > hi[i] ? hi[i] : lo[i]) == limits_.velocity_max[i];
      report.velocity = report.velocity || at_vmax;
      report.position = report.position || !at_vmax;
    }
    wanted[i] = v;
    const double dv = std::abs(v - velocity_[i]);
    const double dv_max = limits_.acceleration_max[i] * t;
    if (together[static_cast<std::size_t>(i)] && dv > dv_max) {
      f = std::min(f, dv_max / dv);
    }
  }
  // Pass 2: the acceleration bound, applied last so it always holds. Each joint moving together
  // changes its velocity by f of the way to its wanted one: within its acceleration bound, and
  // between its last and its wanted velocity, so within the velocity and braking bounds. The
  // braking bound is reachable from any state this limiter produced, so the position limit holds.
  report.acceleration = report.acceleration || f < 1.0;
  JointVector out;
  for (Eigen::Index i = 0; i < kN; ++i) {
    const double v_prev = velocity_[i];
    const double dv_max = limits_.acceleration_max[i] * t;
    double v =
        together[static_cast<std::size_t>(i)] ? v_prev + f * (wanted[i] - v_prev) : wanted[i];
    if (v > v_prev + dv_max) {
      v = v_prev + dv_max;
      report.acceleration = true;
    } else if (v < v_prev - dv_max) {
      v = v_prev - dv_max;
      report.acceleration = true;
    }
    out[i] = last_[i] + v * t;
    velocity_[i] = v;
  }
  // Synchronous until no joint is limited any more and the lag closes in one step.
  synchronous_ = synchronous_ && (f < 1.0 || g < 1.0 || c < 1.0 / t);
  last_ = out;
  previous_target_ = target;
  return out;
}

}  // namespace linetrack::control
