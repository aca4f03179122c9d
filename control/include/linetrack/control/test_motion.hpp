#pragma once
/// @file
/// The test motion of paper sec. 2.1: a controlled, purely translational horizontal motion
/// perpendicular to the line at constant orientation, so that the middle image row sees the same
/// line point in every image. Offsets follow a Hann-windowed sine: zero speed at both ends,
/// bounded amplitude and speed.

#include <chrono>
#include <cstdint>

#include "linetrack/control/types.hpp"

namespace linetrack::control {

struct TestMotionConfig {
  double amplitude_m = 0.02;
  double max_speed_mps = 0.1;
  double duration_s = 3.0;
};

class TestMotion {
 public:
  /// @p direction: unit vector in the base frame, horizontal, perpendicular to the line.
  TestMotion(const TestMotionConfig& config, const Vec3& direction);

  /// Displacement (m, along the direction) at time @p t since the motion started. RT-safe.
  [[nodiscard]] double offset_rt(std::chrono::nanoseconds t) const noexcept;
  [[nodiscard]] const Vec3& direction() const noexcept { return direction_; }
  [[nodiscard]] std::chrono::nanoseconds duration() const noexcept { return duration_; }
  [[nodiscard]] double frequency_hz() const noexcept { return frequency_hz_; }

 private:
  TestMotionConfig config_;
  Vec3 direction_;
  double frequency_hz_ = 0.0;
  std::chrono::nanoseconds duration_{0};
};

}  // namespace linetrack::control
