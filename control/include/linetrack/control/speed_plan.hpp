#pragma once
/// @file
/// Time scaling: the progress along the path, s(t), planned online from the line the camera
/// sees. The geometry (where the line runs) comes from the upper level; this plans when the tool
/// gets there. Two parts:
///  - SpeedEnvelope: the highest speed at each point ahead, from the joint velocity and
///    acceleration the desired path needs there (the inverse kinematics of the seen line every
///    spacing_m, by finite differences), beyond what was seen the speed at which the tightest
///    bend the cell allows (min_bend_radius_m) could begin, and the path's end; then a backward
///    pass so that from every point braking at brake_fraction of the acceleration limit keeps
///    below it (TOPP's velocity limit curve, on a grid).
///  - SpeedPlan: s(k) per loop step, committed commit_steps ahead (the feedforward's horizon: a
///    step it already acts on never moves, else its setpoints would jump), each new step the
///    largest jerk-limited acceleration from which a jerk-limited emergency brake still stays
///    below the envelope (the online trajectory generators' "safe stop" test: ruckig solves the
///    same target exactly, we only need the first step of it).
/// Fixed sizes, RT-safe updates.

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <span>

#include "linetrack/control/kinematics.hpp"
#include "linetrack/control/types.hpp"

namespace linetrack::control {

class UpperLevel;

struct SpeedPlanConfig {
  double start_m = 0.0;
  double end_m = 1.2;
  double speed_mps = 0.7;        ///< the programmed (set) speed: never exceeded
  double accel_mps2 = 3.0;       ///< along-path acceleration limit
  double jerk_mps3 = 30.0;       ///< along-path jerk limit
  double start_delay_s = 0.2;    ///< standing still before the path starts
  std::size_t commit_steps = 1;  ///< steps planned ahead and never changed (feedforward taps + 1)
  /// Speed limits from the seen line (SpeedEnvelope).
  double limit_fraction = 0.6;     ///< of the joint velocity and acceleration limits
  double min_bend_radius_m = 0.1;  ///< the tightest bend the line may have where not yet seen
  double brake_fraction = 0.5;     ///< of accel_mps2, for the envelope's backward pass
  /// The envelope's grid: fine enough for the tightest bend the desired path has (a 25-degree
  /// corner, which the frame's local fit over +-8 mm makes a bend of 11 mm radius: at 10 mm the
  /// central differences missed most of its curvature and the plan met it too fast, 1 to 7
  /// limited setpoints per set speed on sim-fast).
  double spacing_m = 0.0025;
};

/// The highest speed along the path ahead (see the file comment). RT-safe.
class SpeedEnvelope {
 public:
  static constexpr std::size_t kMaxPoints = 64;  ///< 160 mm at the default spacing

  /// Recomputes the envelope from @p from_along to the newest seen point of @p upper, the
  /// inverse kinematics seeded by @p seed (the current desired joints).
  void update_rt(const SpeedPlanConfig& config, const UpperLevel& upper,
                 const ArmKinematics& kinematics, const JointLimits& limits,
                 const JointVector& seed, double from_along) noexcept;
  /// The envelope from given limits at first_m, first_m + spacing_m, ... (at most kMaxPoints)
  /// and the unseen line's speed beyond them: the backward pass of update_rt on them. For tests
  /// and tools; RT-safe.
  void assign_rt(const SpeedPlanConfig& config, double first_m, std::span<const double> limits,
                 double unseen_mps) noexcept;
  /// The speed limit at @p along (linear between grid points; beyond the seen part the unseen
  /// line's; never above the set speed, and braking to rest at the path's end).
  [[nodiscard]] double at_rt(double along) const noexcept;

 private:
  /// The backward pass over limit_[0..n) with the unseen speed beyond.
  void finish_rt(std::size_t n) noexcept;

  std::array<double, kMaxPoints> limit_{};  ///< the backward-passed envelope
  std::size_t count_ = 0;
  double first_ = 0.0;
  double spacing_ = 0.01;
  double unseen_ = 0.0;
  double set_speed_ = 0.0;
  double end_ = 0.0;
  double brake_ = 1.0;
};

/// The state of the plan at one step.
struct PlanState {
  double along = 0.0;  ///< m
  double speed = 0.0;  ///< m/s
  double accel = 0.0;  ///< m/s^2
};

class SpeedPlan {
 public:
  static constexpr std::size_t kCapacity = 512;

  SpeedPlan(const SpeedPlanConfig& config, std::chrono::nanoseconds period) noexcept;

  /// Standing at the start (steps before start_delay_s stand still).
  void reset_rt() noexcept;
  /// Commits the steps up to @p step + commit_steps - 1 under @p envelope. RT-safe.
  void advance_rt(std::int64_t step, const SpeedEnvelope& envelope) noexcept;
  /// s of @p step: committed, or beyond the committed end continued at its speed (up to the
  /// path's end); before the oldest kept step, that one's.
  [[nodiscard]] double along_rt(std::int64_t step) const noexcept;
  [[nodiscard]] PlanState state_rt(std::int64_t step) const noexcept;
  [[nodiscard]] std::int64_t committed_step() const noexcept { return committed_; }
  /// The first step at which the plan moved, -1 before.
  [[nodiscard]] std::int64_t moving_from() const noexcept { return moving_from_; }
  /// The first step at which the plan stood at its end after moving, -1 before.
  [[nodiscard]] std::int64_t ended_at() const noexcept { return ended_at_; }
  [[nodiscard]] const SpeedPlanConfig& config() const noexcept { return config_; }

 private:
  [[nodiscard]] PlanState next_rt(const PlanState& s, const SpeedEnvelope& envelope) const noexcept;
  [[nodiscard]] bool safe_rt(const PlanState& s, const SpeedEnvelope& envelope) const noexcept;

  SpeedPlanConfig config_;
  double period_s_;
  std::int64_t start_steps_;
  std::array<PlanState, kCapacity> ring_{};
  std::int64_t committed_ = -1;
  std::int64_t moving_from_ = -1;
  std::int64_t ended_at_ = -1;
};

}  // namespace linetrack::control
