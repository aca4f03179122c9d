#include "linetrack/control/test_motion.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace linetrack::control {

TestMotion::TestMotion(const TestMotionConfig& config, const Vec3& direction)
    : config_(config), direction_(direction.normalized()) {
  // |d/dt (A w(t) sin(2 pi f t))| <= A (2 pi f + pi / D): choose f so that this stays below the
  // speed bound, with whole periods so the motion ends where it began.
  const double a = config_.amplitude_m;
  const double d = config_.duration_s;
  const double f_max =
      std::max(0.0, (config_.max_speed_mps / a - std::numbers::pi / d) / (2.0 * std::numbers::pi));
  double periods = std::floor(f_max * d);
  double duration = d;
  if (periods < 1.0) {
    // Not one period fits: stretch the duration so that one does, within the speed bound:
    // A (2 pi / D + pi / D) <= v_max.
    periods = 1.0;
    duration = 3.0 * std::numbers::pi * a / config_.max_speed_mps;
  }
  frequency_hz_ = periods / duration;
  duration_ = std::chrono::nanoseconds(static_cast<std::int64_t>(std::ceil(duration * 1e9)));
}

double TestMotion::offset_rt(std::chrono::nanoseconds t_ns) const noexcept {
  const double d = static_cast<double>(duration_.count()) * 1e-9;
  const double t = std::clamp(static_cast<double>(t_ns.count()) * 1e-9, 0.0, d);
  const double w = std::sin(std::numbers::pi * t / d);
  return config_.amplitude_m * w * w * std::sin(2.0 * std::numbers::pi * frequency_hz_ * t);
}

}  // namespace linetrack::control
