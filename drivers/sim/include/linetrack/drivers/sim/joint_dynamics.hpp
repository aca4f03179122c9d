#pragma once
/// @file
/// The manufacturer's joint position controller as the simulated robot has it: per joint a dead
/// time of whole cycles, linear interpolation of the setpoint over each cycle, and a closed-loop
/// second-order lag, integrated exactly on substeps.

#include <Eigen/Core>
#include <cstddef>
#include <vector>

namespace linetrack::drivers::sim {

struct JointDynamicsConfig {
  std::size_t dead_time_steps = 2;
  double bandwidth_hz = 4.0;
  double damping = 0.8;
};

class JointDynamics {
 public:
  JointDynamics(const JointDynamicsConfig& config, double period_s, std::size_t substeps);

  /// At rest at @p q with every queued setpoint equal to q.
  void reset(double q) noexcept;
  /// Queues the setpoint commanded in the current cycle.
  void command(double setpoint) noexcept;
  /// Starts the next cycle: the setpoint ramp for this cycle comes out of the dead time.
  void begin_cycle() noexcept;
  /// Advances one substep.
  void substep() noexcept;
  [[nodiscard]] double position() const noexcept { return x_[0]; }
  [[nodiscard]] double velocity() const noexcept { return x_[1]; }

 private:
  std::size_t dead_time_;
  double period_s_;
  Eigen::Matrix4d phi_;  // exact transition of [q, dq, s, ds] over one substep
  Eigen::Vector4d x_ = Eigen::Vector4d::Zero();
  std::vector<double> queue_;  // queue_[0] newest command
  double pending_ = 0.0;
};

}  // namespace linetrack::drivers::sim
