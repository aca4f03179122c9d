#pragma once
/// @file
/// The simulated arm's motion under its manufacturer's joint controller, behind one interface
/// for the cell (and, next, the CANopen and RSI simulators): `linear` (six independent
/// second-order lags, JointDynamics: exact, for unit tests) or `mujoco` (rigid bodies under a
/// vendor-style servo, MujocoArm). The cell calls it in its own thread (the loop's, on the wall
/// clock): no allocation after construction.

#include <cstdint>
#include <memory>
#include <vector>

#include "linetrack/control/types.hpp"
#include "linetrack/drivers/sim/joint_dynamics.hpp"
#include "linetrack/drivers/sim/mujoco_arm.hpp"

namespace linetrack::drivers::sim {

enum class ArmModel : std::uint8_t { kLinear, kMujoco };

class ArmDynamics {
 public:
  virtual ~ArmDynamics() = default;
  /// At rest at @p q, every queued setpoint q.
  virtual void reset(const control::JointVector& q) noexcept = 0;
  /// Queues the setpoints commanded in the current cycle.
  virtual void command(const control::JointVector& setpoint) noexcept = 0;
  /// Starts the next cycle (the dead time's setpoint becomes this cycle's ramp).
  virtual void begin_cycle() noexcept = 0;
  /// Advances one substep of the cell.
  virtual void substep() noexcept = 0;
  /// The joints as the encoders measure them (the motor side of an elastic gear).
  [[nodiscard]] virtual control::JointVector position() const noexcept = 0;
  [[nodiscard]] virtual control::JointVector velocity() const noexcept = 0;
  /// Where the links are (the camera's pose): position() unless the gears are elastic.
  [[nodiscard]] virtual control::JointVector link_position() const noexcept { return position(); }
};

/// Six JointDynamics.
class LinearArm final : public ArmDynamics {
 public:
  LinearArm(const std::array<JointDynamicsConfig, control::kJoints>& joints, double period_s,
            std::size_t substeps);
  void reset(const control::JointVector& q) noexcept override;
  void command(const control::JointVector& setpoint) noexcept override;
  void begin_cycle() noexcept override;
  void substep() noexcept override;
  [[nodiscard]] control::JointVector position() const noexcept override;
  [[nodiscard]] control::JointVector velocity() const noexcept override;

 private:
  std::vector<JointDynamics> joints_;
};

/// MujocoArm behind the interface.
class RigidBodyArm final : public ArmDynamics {
 public:
  RigidBodyArm(const MujocoArmConfig& config, double period_s, std::size_t substeps)
      : arm_(config, period_s, substeps) {}
  void reset(const control::JointVector& q) noexcept override { arm_.reset(q); }
  void command(const control::JointVector& setpoint) noexcept override { arm_.command(setpoint); }
  void begin_cycle() noexcept override { arm_.begin_cycle(); }
  void substep() noexcept override { arm_.substep(); }
  [[nodiscard]] control::JointVector position() const noexcept override { return arm_.position(); }
  [[nodiscard]] control::JointVector velocity() const noexcept override { return arm_.velocity(); }
  [[nodiscard]] control::JointVector link_position() const noexcept override {
    return arm_.link_position();
  }
  [[nodiscard]] const MujocoArm& arm() const noexcept { return arm_; }

 private:
  MujocoArm arm_;
};

/// The arm @p model from its configs (@p joints for linear, @p mujoco for mujoco), one cycle of
/// @p period_s in @p substeps. @p transport_cycles of the dead time are the caller's own
/// transport (RSI: a reply takes effect at the controller's next cycle; CANopen: the RPDO at
/// the next SYNC), taken off the arm's. Throws std::runtime_error (the MuJoCo model's file).
std::unique_ptr<ArmDynamics> make_arm(
    ArmModel model, const std::array<JointDynamicsConfig, control::kJoints>& joints,
    const MujocoArmConfig& mujoco, double period_s, std::size_t substeps,
    std::size_t transport_cycles = 0);

}  // namespace linetrack::drivers::sim
