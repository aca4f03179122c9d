#include "linetrack/adapt/adaptation.hpp"

#include <algorithm>
#include <cmath>

namespace linetrack::adapt {
namespace {

double step_towards(double from, double to, double max_step, double bound) {
  const double limited = from + std::clamp(to - from, -max_step, max_step);
  return std::clamp(limited, -bound, bound);
}

}  // namespace

control::CalibrationParams guard_parameters(const control::CalibrationParams& current,
                                            const control::CalibrationParams& proposed,
                                            double elapsed_s, const GuardConfig& g) {
  control::CalibrationParams out = proposed;
  if (!std::isfinite(proposed.time_offset_s) ||
      !std::isfinite(proposed.optical_axis_rotation_rad) || !std::isfinite(proposed.scale_error) ||
      !std::isfinite(elapsed_s)) {
    return current;  // never publish a non-finite parameter
  }
  out.time_offset_s = step_towards(current.time_offset_s, proposed.time_offset_s,
                                   g.max_rate_time_offset * elapsed_s, g.max_abs_time_offset_s);
  out.optical_axis_rotation_rad =
      step_towards(current.optical_axis_rotation_rad, proposed.optical_axis_rotation_rad,
                   g.max_rate_rotation_rad_s * elapsed_s, g.max_abs_rotation_rad);
  out.scale_error = step_towards(current.scale_error, proposed.scale_error,
                                 g.max_rate_scale_per_s * elapsed_s, g.max_abs_scale_error);
  return out;
}

Adaptation::Adaptation(const rt::CycleSetup& setup, const AdaptationConfig& config,
                       const control::CalibrationParams& initial)
    : setup_(setup),
      config_(config),
      kinematics_(setup_.dh),
      camera_(kinematics_, setup_.mount, setup_.reference.work_frame),
      rotation_(camera_, config_.rotation),
      params_(initial) {}

void Adaptation::new_run() {
  history_.clear_rt();
  frames_since_update_ = 0;
  last_publish_tick_ = -1;
  // Frames of the previous run must not pair with frames of the next one (steps restart at 0).
  rotation_.forget_frames();
}

bool Adaptation::consume(const rt::CycleRecord& record) {
  if (record.run_id != run_id_) {
    run_id_ = record.run_id;  // a new run: steps restart, frames must not pair across runs
    new_run();
  }
  if (record.robot_status == drivers::DriverStatus::kOk) {
    history_.push_rt(record.stamp, record.q_measured);
  }
  if (!config_.online_rotation || !record.frame || record.motion != rt::Motion::kTrack ||
      record.rows.count == 0) {
    return false;
  }
  FrameRecord f;
  f.step = record.frame_step;
  f.rows = record.rows;
  control::CalibrationParams later = params_;
  later.time_offset_s += kTimeOffsetProbeS;
  if (!camera_.camera_pose_at_rt(history_, record.trigger_stamp, params_, f.camera) ||
      !camera_.camera_pose_at_rt(history_, record.trigger_stamp, later, f.camera_later)) {
    return false;
  }
  rotation_.add_frame(f, params_);
  if (++frames_since_update_ < config_.update_every_frames) {
    return false;
  }
  frames_since_update_ = 0;
  const RotationEstimate e = rotation_.estimate();
  last_estimate_ = e;
  ++estimates_;
  last_estimate_tick_ = record.tick;
  if (!e.accepted) {
    return false;
  }
  control::CalibrationParams proposed = params_;
  proposed.optical_axis_rotation_rad = e.rotation_rad;
  const double period_s = static_cast<double>(setup_.period.count()) * 1e-9;
  const double elapsed = last_publish_tick_ < 0
                             ? period_s * static_cast<double>(config_.update_every_frames)
                             : period_s * static_cast<double>(record.tick - last_publish_tick_);
  const control::CalibrationParams next =
      guard_parameters(params_, proposed, elapsed, config_.guard);
  if (next.optical_axis_rotation_rad == params_.optical_axis_rotation_rad &&
      next.time_offset_s == params_.time_offset_s && next.scale_error == params_.scale_error) {
    return false;
  }
  params_ = next;
  ++params_.version;
  last_publish_tick_ = record.tick;
  return true;
}

}  // namespace linetrack::adapt
