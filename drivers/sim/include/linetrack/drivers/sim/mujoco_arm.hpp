#pragma once
/// @file
/// The simulated arm as rigid bodies (MuJoCo 2.2, headless) under a vendor-style servo: per joint
/// a cascade of a position P loop and a velocity PI loop with the vendor's velocity feedforward,
/// at its own servo rate, fed the robot interface's setpoints behind the interpolation dead time
/// (whole interface cycles, each setpoint ramped over its cycle as the vendor's interpolator
/// does); the joint torque saturates at the servo's limit (the integrator then stops: no windup).
/// Gravity, the links' inertia and their coupling, joint damping, Coulomb friction and the rotor
/// inertia through the gear are the model's (config/arm/*.xml); optionally each joint's gear is
/// elastic (MujocoArmConfig::joint_stiffness). Not RT: the simulated cell's.

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include "linetrack/control/types.hpp"

namespace linetrack::drivers::sim {

struct JointServoConfig {
  double position_gain_per_s = 25.0;       ///< velocity demand per rad of position error (P)
  double velocity_gain_nms = 0.0;          ///< torque per rad/s of velocity error (PI, P part)
  double velocity_integral_time_s = 0.02;  ///< the PI's integral time
  double velocity_feedforward = 1.0;       ///< share of the setpoint's velocity fed forward
  double torque_limit_nm = 1000.0;         ///< at the joint (motor torque through the gear)
};

struct MujocoArmConfig {
  std::string model_file;           ///< MJCF with six hinges j1..j6 in chain order
  double servo_rate_hz = 2000.0;    ///< one servo tick per physics step (the model's timestep)
  std::size_t dead_time_steps = 2;  ///< interface cycles from a setpoint to its ramp's start
  std::array<JointServoConfig, control::kJoints> joints{};
  /// Joint elasticity: the gear between motor and link as a spring of this stiffness (N m/rad;
  /// 0: rigid) and damping (N m s/rad). An elastic joint i gets a second hinge e<i> on j<i>'s axis
  /// in the same body (the two turn in series: link = motor + deflection); j<i> keeps the rotor
  /// inertia (armature), the friction and the servo's torque, and its encoder is the motor's.
  std::array<double, control::kJoints> joint_stiffness{};
  std::array<double, control::kJoints> joint_spring_damping{};
};

struct MujocoArmStats {
  std::uint64_t servo_ticks = 0;
  std::uint64_t saturated_ticks = 0;  ///< ticks in which some joint's torque hit its limit
};

class MujocoArm {
 public:
  /// Loads the model and checks it (six hinges, the timestep one servo tick, whole physics
  /// steps per substep of @p period_s / @p substeps, elastic gears the physics step can
  /// integrate). Throws std::runtime_error naming the file.
  MujocoArm(const MujocoArmConfig& config, double period_s, std::size_t substeps);
  ~MujocoArm();
  MujocoArm(MujocoArm&&) noexcept;
  MujocoArm& operator=(MujocoArm&&) noexcept;

  /// At rest at @p q, every queued setpoint q, the velocity integrators holding gravity.
  void reset(const control::JointVector& q) noexcept;
  /// Queues the setpoints commanded in the current cycle.
  void command(const control::JointVector& setpoint) noexcept;
  /// Starts the next cycle: the ramp for this cycle comes out of the dead time.
  void begin_cycle() noexcept;
  /// Advances one substep (the servo ticks and physics steps inside it).
  void substep() noexcept;
  /// The motor side (what the encoders measure, through the gear ratio).
  [[nodiscard]] control::JointVector position() const noexcept;
  [[nodiscard]] control::JointVector velocity() const noexcept;
  /// Where the links are: the motor side plus each elastic joint's deflection.
  [[nodiscard]] control::JointVector link_position() const noexcept;
  /// The joint torques the servo applied in its last tick.
  [[nodiscard]] control::JointVector torque() const noexcept;
  [[nodiscard]] const MujocoArmStats& stats() const noexcept;
  /// Each elastic gear's natural frequency against the link it carries, at the pose of the last
  /// reset (0: a rigid joint).
  [[nodiscard]] std::array<double, control::kJoints> elastic_frequencies_hz() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace linetrack::drivers::sim
