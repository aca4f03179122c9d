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
  // A non-finite target (NaN from upstream) must never reach the robot: hold the last target.
  const bool finite = target_in.allFinite();
  report.non_finite = report.non_finite || !finite;
  const JointVector target = finite ? target_in : previous_target_;
  // Pass 1, per joint: the velocity wanted and its velocity/position bounds.
  JointVector wanted;
  std::array<bool, kJoints> inside{};  // the last velocity lies within this step's bounds
  double f = 1.0;  // the common fraction of the wanted velocity change that every joint allows
  for (Eigen::Index i = 0; i < static_cast<Eigen::Index>(kJoints); ++i) {
    const double a = limits_.acceleration_max[i];
    const double vmax = limits_.velocity_max[i];
    const double v_prev = velocity_[i];
    // Follow the target's own velocity and close any lag left by earlier limiting no faster
    // than a braking profile allows: chasing the target position directly would overshoot and
    // chatter between the acceleration bounds.
    const double v_target = (target[i] - previous_target_[i]) / t;
    const double lag = previous_target_[i] - last_[i];
    const double catch_up = std::min(std::abs(lag) / t, std::sqrt(a * std::abs(lag)));
    double v = v_target + std::copysign(catch_up, lag);

    // Highest speed from which the joint still stops before the limit with deceleration a,
    // counting the distance covered in this step: v*t + v^2/(2a) <= distance.
    const double room_up = std::max(0.0, limits_.position_max[i] - last_[i]);
    const double room_down = std::max(0.0, last_[i] - limits_.position_min[i]);
    const double v_up = -a * t + std::sqrt(a * a * t * t + 2.0 * a * room_up);
    const double v_down = -(-a * t + std::sqrt(a * a * t * t + 2.0 * a * room_down));

    const double hi = std::min(vmax, v_up);
    const double lo = std::max(-vmax, v_down);
    if (v > hi) {
      v = hi;
      report.velocity = report.velocity || hi == vmax;
      report.position = report.position || hi != vmax;
    } else if (v < lo) {
      v = lo;
      report.velocity = report.velocity || lo == -vmax;
      report.position = report.position || lo != -vmax;
    }
    wanted[i] = v;
    inside[static_cast<std::size_t>(i)] = v_prev >= lo && v_prev <= hi;
    const double dv = std::abs(v - v_prev);
    if (synchronous_ && inside[static_cast<std::size_t>(i)] && dv > a * t) {
      f = std::min(f, a * t / dv);
    }
  }
  // Pass 2: the acceleration bound. After the robot held or moved on without us, until the
  // joints move as wanted again, joints whose velocity lies within its bounds change it by the
  // same fraction f of what they want (path-synchronous: the joints keep the direction of the
  // wanted motion, so the re-acceleration lags along the path instead of bending away from it,
  // joint by joint; in ordinary tracking each joint is limited on its own, which follows tight
  // bends more closely); each stays within its acceleration bound, and
  // between its last and its wanted velocity, so within the velocity and braking bounds. A
  // joint outside them (braking towards a position limit) is limited on its own. The
  // acceleration bound is applied last so it always holds; the braking bound is reachable from
  // any state this limiter produced, so the position limit holds as well.
  report.acceleration = report.acceleration || f < 1.0;
  synchronous_ = synchronous_ && f < 1.0;
  JointVector out;
  for (Eigen::Index i = 0; i < static_cast<Eigen::Index>(kJoints); ++i) {
    const double a = limits_.acceleration_max[i];
    const double v_prev = velocity_[i];
    double v = wanted[i];
    if (inside[static_cast<std::size_t>(i)]) {
      v = v_prev + f * (wanted[i] - v_prev);
    }
    const double v_acc_hi = v_prev + a * t;
    const double v_acc_lo = v_prev - a * t;
    if (v > v_acc_hi) {
      v = v_acc_hi;
      report.acceleration = true;
    } else if (v < v_acc_lo) {
      v = v_acc_lo;
      report.acceleration = true;
    }
    out[i] = last_[i] + v * t;
    velocity_[i] = v;
  }
  last_ = out;
  previous_target_ = target;
  return out;
}

}  // namespace linetrack::control
