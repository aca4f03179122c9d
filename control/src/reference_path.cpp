#include "linetrack/control/reference_path.hpp"

#include <algorithm>
#include <cmath>

namespace linetrack::control {
namespace {
double seconds(std::chrono::nanoseconds t) { return static_cast<double>(t.count()) * 1e-9; }
}  // namespace

ReferencePath::ReferencePath(const ReferencePathConfig& config) : config_(config) {
  const double length = config_.end_m - config_.start_m;
  const double a = config_.accel_mps2;
  const double v = config_.speed_mps;
  if (v * v / a <= length) {
    peak_speed_ = v;
    accel_time_s_ = v / a;
    cruise_time_s_ = (length - v * v / a) / v;
  } else {  // triangular profile: never reaches cruise speed
    peak_speed_ = std::sqrt(a * length);
    accel_time_s_ = peak_speed_ / a;
    cruise_time_s_ = 0.0;
  }
  duration_ = std::chrono::nanoseconds(
      static_cast<std::int64_t>(std::ceil((2.0 * accel_time_s_ + cruise_time_s_) * 1e9)));
  const Mat3 w = config_.work_frame.linear();
  camera_orientation_.col(0) = w.col(1);
  camera_orientation_.col(1) = w.col(0);
  camera_orientation_.col(2) = -w.col(2);
}

double ReferencePath::along_rt(std::chrono::nanoseconds t_ns) const noexcept {
  const double t = std::max(0.0, seconds(t_ns));
  const double a = config_.accel_mps2;
  const double ta = accel_time_s_;
  const double tc = cruise_time_s_;
  double s = 0.0;
  if (t < ta) {
    s = 0.5 * a * t * t;
  } else if (t < ta + tc) {
    s = 0.5 * a * ta * ta + peak_speed_ * (t - ta);
  } else {
    const double td = std::min(t - ta - tc, ta);
    s = 0.5 * a * ta * ta + peak_speed_ * tc + peak_speed_ * td - 0.5 * a * td * td;
  }
  return config_.start_m + s;
}

double ReferencePath::speed_rt(std::chrono::nanoseconds t_ns) const noexcept {
  const double t = std::max(0.0, seconds(t_ns));
  const double ta = accel_time_s_;
  if (t < ta) {
    return config_.accel_mps2 * t;
  }
  if (t < ta + cruise_time_s_) {
    return peak_speed_;
  }
  return std::max(0.0, peak_speed_ - config_.accel_mps2 * (t - ta - cruise_time_s_));
}

bool ReferencePath::cruising_rt(std::chrono::nanoseconds t_ns) const noexcept {
  const double t = seconds(t_ns);
  return cruise_time_s_ > 0.0 && t >= accel_time_s_ && t < accel_time_s_ + cruise_time_s_;
}

Vec3 ReferencePath::tcp_position_rt(double along, double lateral) const noexcept {
  return config_.work_frame * Vec3(along, lateral, config_.tcp_height_m);
}

}  // namespace linetrack::control
