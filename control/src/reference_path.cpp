#include "linetrack/control/reference_path.hpp"

#include <algorithm>
#include <cmath>

namespace linetrack::control {
namespace {
double seconds(std::chrono::nanoseconds t) { return static_cast<double>(t.count()) * 1e-9; }
}  // namespace

ReferencePath::ReferencePath(const ReferencePathConfig& config) : config_(config) {
  // Speed ramps v = V (3 tau^2 - 2 tau^3) over Ta: peak acceleration 1.5 V / Ta = accel_mps2 and
  // no jumps in acceleration, so the feedforward never needs an impulse the limits would clip.
  const double length = config_.end_m - config_.start_m;
  const double a = config_.accel_mps2;
  peak_speed_ = std::min(config_.speed_mps, std::sqrt(a * length / 1.5));
  accel_time_s_ = 1.5 * peak_speed_ / a;
  cruise_time_s_ = std::max(0.0, (length - peak_speed_ * accel_time_s_) / peak_speed_);
  duration_ = std::chrono::nanoseconds(static_cast<std::int64_t>(
      std::ceil((config_.start_delay_s + 2.0 * accel_time_s_ + cruise_time_s_) * 1e9)));
  const Mat3 w = config_.work_frame.linear();
  camera_orientation_.col(0) = w.col(1);
  camera_orientation_.col(1) = w.col(0);
  camera_orientation_.col(2) = -w.col(2);
}

double ReferencePath::along_rt(std::chrono::nanoseconds t_ns) const noexcept {
  const double t = std::max(0.0, seconds(t_ns) - config_.start_delay_s);
  const double ta = accel_time_s_;
  const double tc = cruise_time_s_;
  const double v = peak_speed_;
  double s = 0.0;
  if (t < ta) {
    const double u = t / ta;
    s = v * ta * (u * u * u - 0.5 * u * u * u * u);
  } else if (t < ta + tc) {
    s = 0.5 * v * ta + v * (t - ta);
  } else {
    const double u = std::min(1.0, (t - ta - tc) / ta);
    s = 0.5 * v * ta + v * tc + v * ta * (u - u * u * u + 0.5 * u * u * u * u);
  }
  return config_.start_m + s;
}

bool ReferencePath::cruising_rt(std::chrono::nanoseconds t_ns) const noexcept {
  const double t = seconds(t_ns) - config_.start_delay_s;
  return cruise_time_s_ > 0.0 && t >= accel_time_s_ && t < accel_time_s_ + cruise_time_s_;
}

Vec3 ReferencePath::tcp_position_rt(double along, double lateral) const noexcept {
  return config_.work_frame * Vec3(along, lateral, config_.tcp_height_m);
}

}  // namespace linetrack::control
