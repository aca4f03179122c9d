#include "linetrack/drivers/sim/joint_dynamics.hpp"

#include <numbers>
#include <unsupported/Eigen/MatrixFunctions>

namespace linetrack::drivers::sim {

JointDynamics::JointDynamics(const JointDynamicsConfig& config, double period_s,
                             std::size_t substeps)
    : dead_time_(config.dead_time_steps),
      period_s_(period_s),
      queue_(config.dead_time_steps + 2, 0.0) {
  const double w = 2.0 * std::numbers::pi * config.bandwidth_hz;
  const double z = config.damping;
  // q'' = w^2 (s - q) - 2 z w q', with the setpoint s ramping at a constant rate ds per cycle.
  Eigen::Matrix4d a = Eigen::Matrix4d::Zero();
  a(0, 1) = 1.0;
  a(1, 0) = -w * w;
  a(1, 1) = -2.0 * z * w;
  a(1, 2) = w * w;
  a(2, 3) = 1.0;
  phi_ = (a * (period_s / static_cast<double>(substeps))).exp();
}

void JointDynamics::reset(double q) noexcept {
  std::fill(queue_.begin(), queue_.end(), q);
  pending_ = q;
  x_ << q, 0.0, q, 0.0;
}

void JointDynamics::command(double setpoint) noexcept { pending_ = setpoint; }

void JointDynamics::begin_cycle() noexcept {
  // Shift the newest command in; the ramp of this cycle goes from the command of d+1 cycles ago
  // to the command of d cycles ago.
  for (std::size_t i = queue_.size() - 1; i > 0; --i) {
    queue_[i] = queue_[i - 1];
  }
  queue_[0] = pending_;
  const double from = queue_[dead_time_ + 1];
  const double to = queue_[dead_time_];
  x_[2] = from;
  x_[3] = (to - from) / period_s_;
}

void JointDynamics::substep() noexcept { x_ = phi_ * x_; }

}  // namespace linetrack::drivers::sim
