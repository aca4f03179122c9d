#include "linetrack/drivers/sim/arm_dynamics.hpp"

#include <algorithm>

namespace linetrack::drivers::sim {

LinearArm::LinearArm(const std::array<JointDynamicsConfig, control::kJoints>& joints,
                     double period_s, std::size_t substeps) {
  joints_.reserve(control::kJoints);
  for (const JointDynamicsConfig& c : joints) {
    joints_.emplace_back(c, period_s, substeps);
  }
}

void LinearArm::reset(const control::JointVector& q) noexcept {
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    joints_[j].reset(q[static_cast<Eigen::Index>(j)]);
  }
}

void LinearArm::command(const control::JointVector& setpoint) noexcept {
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    joints_[j].command(setpoint[static_cast<Eigen::Index>(j)]);
  }
}

void LinearArm::begin_cycle() noexcept {
  for (JointDynamics& j : joints_) {
    j.begin_cycle();
  }
}

void LinearArm::substep() noexcept {
  for (JointDynamics& j : joints_) {
    j.substep();
  }
}

control::JointVector LinearArm::position() const noexcept {
  control::JointVector q;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    q[static_cast<Eigen::Index>(j)] = joints_[j].position();
  }
  return q;
}

control::JointVector LinearArm::velocity() const noexcept {
  control::JointVector v;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    v[static_cast<Eigen::Index>(j)] = joints_[j].velocity();
  }
  return v;
}

std::unique_ptr<ArmDynamics> make_arm(
    ArmModel model, const std::array<JointDynamicsConfig, control::kJoints>& joints,
    const MujocoArmConfig& mujoco, double period_s, std::size_t substeps,
    std::size_t transport_cycles) {
  if (model == ArmModel::kMujoco) {
    MujocoArmConfig m = mujoco;
    m.dead_time_steps -= std::min(m.dead_time_steps, transport_cycles);
    return std::make_unique<RigidBodyArm>(m, period_s, substeps);
  }
  std::array<JointDynamicsConfig, control::kJoints> j = joints;
  for (JointDynamicsConfig& c : j) {
    c.dead_time_steps -= std::min(c.dead_time_steps, transport_cycles);
  }
  return std::make_unique<LinearArm>(j, period_s, substeps);
}

}  // namespace linetrack::drivers::sim
