#pragma once
/// @file
/// The programmed (reference) path: a straight line along the x axis of the work frame at a
/// constant TCP height, started after a delay (so the feedforward sees the start coming) with
/// smooth speed ramps (continuous acceleration) to a cruise speed. Lateral (work y) positions come
/// from the camera; everything else from this path (paper eq. 1: DOF the image cannot determine).

#include <chrono>

#include "linetrack/control/types.hpp"

namespace linetrack::control {

struct ReferencePathConfig {
  /// Work frame in the robot base frame: origin on the nominal work plane, x along the path,
  /// z up (away from the work plane).
  Pose work_frame = Pose::Identity();
  double tcp_height_m = 0.25;
  double start_m = 0.0;
  double end_m = 1.2;
  double speed_mps = 0.7;
  double accel_mps2 = 3.0;  ///< peak acceleration of the ramps
  double start_delay_s = 0.2;
};

class ReferencePath {
 public:
  explicit ReferencePath(const ReferencePathConfig& config);

  /// Along-track position s(t) in the work frame (m). RT-safe.
  [[nodiscard]] double along_rt(std::chrono::nanoseconds t) const noexcept;
  /// True while the profile is at its constant cruise speed.
  [[nodiscard]] bool cruising_rt(std::chrono::nanoseconds t) const noexcept;
  /// TCP position in the base frame for along-track s and lateral offset. RT-safe.
  [[nodiscard]] Vec3 tcp_position_rt(double along, double lateral) const noexcept;
  /// Orientation of the camera along the path: z down onto the work plane, y along the path.
  [[nodiscard]] const Mat3& camera_orientation() const noexcept { return camera_orientation_; }
  [[nodiscard]] std::chrono::nanoseconds duration() const noexcept { return duration_; }
  /// Where the cruise's straight line s = s0 + v t meets t = 0: the cruise's steps lie on
  /// s0 + k v T.
  [[nodiscard]] double cruise_origin_m() const noexcept {
    return config_.start_m - peak_speed_ * (config_.start_delay_s + 0.5 * accel_time_s_);
  }
  [[nodiscard]] double peak_speed_mps() const noexcept { return peak_speed_; }
  /// The stretch of path the profile cruises on (empty where it never reaches its peak).
  [[nodiscard]] double cruise_from_m() const noexcept {
    return config_.start_m + 0.5 * peak_speed_ * accel_time_s_;
  }
  [[nodiscard]] double cruise_to_m() const noexcept {
    return cruise_from_m() + peak_speed_ * cruise_time_s_;
  }
  [[nodiscard]] const ReferencePathConfig& config() const noexcept { return config_; }

 private:
  ReferencePathConfig config_;
  double accel_time_s_ = 0.0;
  double cruise_time_s_ = 0.0;
  double peak_speed_ = 0.0;
  std::chrono::nanoseconds duration_{0};
  Mat3 camera_orientation_;
};

}  // namespace linetrack::control
