#pragma once
/// @file
/// The adaptation beside the loop: consumes the loop's cycle records, estimates the rotation of
/// the camera about its optical axis during tracking (eq. 15), applies the guard rails (bounds,
/// maximum rate, excitation) and decides when a new parameter set is published. Not RT: it runs
/// in the adaptation thread; the loop never waits for it.

#include <cstdint>

#include "linetrack/adapt/rotation_estimator.hpp"
#include "linetrack/control/calibration.hpp"
#include "linetrack/control/camera_module.hpp"
#include "linetrack/control/kinematics.hpp"
#include "linetrack/control/pose_history.hpp"
#include "linetrack/rt/cycle.hpp"

namespace linetrack::adapt {

/// Bounds and maximum rates of change of the published parameters.
struct GuardConfig {
  double max_abs_time_offset_s = 0.05;
  double max_abs_rotation_rad = 0.1;
  double max_abs_scale_error = 0.05;
  double max_rate_time_offset = 0.05;  ///< s per s
  double max_rate_rotation_rad_s = 0.05;
  double max_rate_scale_per_s = 0.05;
};

/// Clamps a proposed parameter set to the bounds and to the rates over @p elapsed_s.
control::CalibrationParams guard_parameters(const control::CalibrationParams& current,
                                            const control::CalibrationParams& proposed,
                                            double elapsed_s, const GuardConfig& guard);

struct AdaptationConfig {
  bool online_rotation = true;
  std::size_t update_every_frames = 5;
  RotationConfig rotation;
  GuardConfig guard;
};

class Adaptation {
 public:
  Adaptation(const rt::CycleSetup& setup, const AdaptationConfig& config,
             const control::CalibrationParams& initial);

  /// Takes one cycle record; true when params() changed and should be published.
  bool consume(const rt::CycleRecord& record);

  [[nodiscard]] const control::CalibrationParams& params() const noexcept { return params_; }
  [[nodiscard]] RotationEstimate rotation() const { return rotation_.estimate(); }
  /// The estimate of the last update (every update_every_frames frames), accepted or not, and
  /// how many updates there were: what the live view shows converging.
  [[nodiscard]] const RotationEstimate& last_estimate() const noexcept { return last_estimate_; }
  [[nodiscard]] std::uint64_t estimates() const noexcept { return estimates_; }
  [[nodiscard]] std::int64_t last_estimate_tick() const noexcept { return last_estimate_tick_; }
  /// Forget the frames (a new run starts at another place); the estimate window is kept.
  void new_run();

 private:
  rt::CycleSetup setup_;
  AdaptationConfig config_;
  control::ArmKinematics kinematics_;
  control::CameraModule camera_;
  control::PoseHistory history_;
  RotationEstimator rotation_;
  control::CalibrationParams params_;
  std::size_t frames_since_update_ = 0;
  RotationEstimate last_estimate_;
  std::uint64_t estimates_ = 0;
  std::int64_t last_estimate_tick_ = -1;
  std::int64_t last_publish_tick_ = -1;
  std::uint32_t run_id_ = 0;
};

}  // namespace linetrack::adapt
