#include "linetrack/rt/cycle.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <span>

#include "linetrack/vision/width_gate.hpp"

namespace linetrack::rt {
namespace {

control::JointVector to_vector(const drivers::JointArray& a) noexcept {
  control::JointVector q;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    q[static_cast<Eigen::Index>(j)] = a[j];
  }
  return q;
}

vision::ExtractorConfig widened(vision::ExtractorConfig c, int factor) {
  c.search_halfwidth_px *= factor;
  return c;
}

}  // namespace

control::SpeedPlanConfig plan_config(const CycleSetup& setup) noexcept {
  control::SpeedPlanConfig c = setup.speed_plan;
  const auto& r = setup.reference;
  c.start_m = r.start_m;
  c.end_m = r.end_m;
  // Never faster than the rows' grid (beyond it the rows planned for its steps would leave the
  // image), or with the rows on the grid than the speed at which the committed steps stay in view.
  const double cap = setup.upper.max_plan_speed_mps > 0.0 ? setup.upper.max_plan_speed_mps
                                                          : setup.upper.grid_speed_mps;
  c.speed_mps = cap > 0.0 ? std::min(r.speed_mps, cap) : r.speed_mps;
  c.accel_mps2 = r.accel_mps2;
  c.start_delay_s = r.start_delay_s;
  // A step the feedforward acts on is never moved: its setpoints would jump.
  c.commit_steps = (setup.feedforward_enabled ? setup.feedforward.future_taps : 0) + 1;
  return c;
}

control::JointLimits commanded_limits(const control::JointLimits& limits, double margin) noexcept {
  control::JointLimits l = limits;
  const control::JointVector shrink = 0.5 * margin * (limits.position_max - limits.position_min);
  l.position_min += shrink;
  l.position_max -= shrink;
  l.velocity_max *= 1.0 - margin;
  l.acceleration_max *= 1.0 - margin;
  return l;
}

Cycle::Cycle(const CycleSetup& setup, CycleDrivers drivers)
    : setup_(setup),
      drivers_(drivers),
      kinematics_(setup_.dh),
      reference_(setup_.reference),
      plan_(plan_config(setup_), setup_.period),
      camera_module_(kinematics_, setup_.mount, setup_.reference.work_frame),
      upper_(reference_, camera_module_, setup_.upper, setup_.period),
      extractor_(setup_.extractor),
      retry_extractor_(widened(setup_.extractor, kRetryWidening)),
      limits_(commanded_limits(setup_.limits, setup_.limit_margin)),
      limiter_(limits_, static_cast<double>(setup_.period.count()) * 1e-9),
      period_s_(static_cast<double>(setup_.period.count()) * 1e-9) {
  if (setup_.time_scaling) {
    upper_.use_plan(&plan_);
  }
}

void Cycle::robot_held_rt(std::int64_t skipped_slots) noexcept {
  // Applied at the next step, once the robot said whether it held (step_rt).
  robot_held_ = true;
  held_slots_ += std::max<std::int64_t>(skipped_slots, 0);
}

std::size_t Cycle::horizon() const noexcept {
  return setup_.feedforward_enabled ? setup_.feedforward.future_taps : 0;
}

void Cycle::start_rt(const control::JointVector& q, std::chrono::nanoseconds epoch) noexcept {
  motion_ = Motion::kTrack;
  epoch_ = epoch;
  have_sample_ = false;
  step_offset_ = 0;
  silent_slots_ = 0;
  vision_restart_ = true;
  ++run_id_;
  limiter_.reset_rt(q);
  history_.clear_rt();
  past_desired_.fill(q);
  last_column_.fill(-1.0);
  width_reference_ = 0.0;
  const control::Vec3 tcp_work =
      setup_.reference.work_frame.inverse() *
      (kinematics_.forward_rt(q) * setup_.mount.flange_to_tcp).translation();
  upper_.reset_rt(tcp_work.y());
  plan_.reset_rt();
}

void Cycle::hold_rt(const control::JointVector& q) noexcept {
  hold_flange_ = kinematics_.forward_rt(q);
  motion_ = Motion::kHold;
}

void Cycle::start_test_motion_rt(const control::TestMotion& motion,
                                 std::int64_t start_tick) noexcept {
  test_motion_ = &motion;
  test_motion_start_ = start_tick - step_offset_;
  motion_ = Motion::kTestMotion;
}

control::Pose Cycle::desired_flange_rt(std::int64_t step) const noexcept {
  switch (motion_) {
    case Motion::kTrack:
      return upper_.desired_flange_rt(step);
    case Motion::kHold:
      return hold_flange_;
    case Motion::kTestMotion: {
      control::Pose p = hold_flange_;
      p.translation() += test_motion_->direction() *
                         test_motion_->offset_rt((step - test_motion_start_) * setup_.period);
      return p;
    }
  }
  return hold_flange_;
}

bool Cycle::pose_at_row_rt(const drivers::FrameInfo& info, double row,
                           const control::CalibrationParams& params,
                           control::Pose& camera) const noexcept {
  return std::isfinite(row) &&
         camera_module_.camera_pose_at_rt(
             history_, info.trigger_stamp + setup_.intrinsics.row_time_offset(row), params, camera);
}

void Cycle::plan_rows_at_their_instants_rt(const drivers::FrameInfo& info,
                                           const control::CalibrationParams& params,
                                           const control::Pose& camera) noexcept {
  // A rolling shutter: where the planned point appears in the image depends on when its row is
  // exposed. From the frame's pose the row, from the row's instant its pose, the point projected
  // again: twice (the row moves by the camera's motion over a few ms, the second pass by far
  // less). A row planned so sees the planned point, not one some mm along the line from it.
  const vision::Intrinsics& in = setup_.intrinsics;
  control::CalibrationParams unscaled = params;
  unscaled.scale_error = 0.0;
  for (std::size_t i = 0; i < rows_.count; ++i) {
    control::Vec3 on_plane;
    if (!rows_.valid[i] ||
        !camera_module_.line_point_rt(camera, rows_.xi[i], rows_.eta[i], unscaled, on_plane)) {
      continue;
    }
    const control::Vec3 world = camera_module_.work_frame() * on_plane;
    for (int pass = 0; pass < 2; ++pass) {
      double u = 0.0;
      double v = 0.0;
      in.pixel_of(rows_.xi[i], rows_.eta[i], u, v);
      control::Pose at_row;
      if (!pose_at_row_rt(info, v, params, at_row) ||
          !camera_module_.project_rt(at_row, world, params, rows_.xi[i], rows_.eta[i])) {
        rows_.valid[i] = false;
        break;
      }
    }
  }
}

void Cycle::measure_frame_rt(const drivers::FrameInfo& info,
                             const control::CalibrationParams& params,
                             CycleRecord& record) noexcept {
  record.frame = true;
  record.frame_id = info.frame_id;
  record.trigger_stamp = info.trigger_stamp;
  // The step a frame belongs to: the loop tick of the pulse that exposed it (a camera tied to
  // the loop's pulses; on the plan's clock, less the slots the robot held), else its trigger
  // stamp in periods since the epoch of the run, or (on the robot's clock) in periods before
  // the newest joint sample, rounded to the nearest.
  std::int64_t j = (info.trigger_stamp - epoch_ + setup_.period / 2) / setup_.period;
  if (info.trigger_tick >= 0) {
    j = info.trigger_tick - step_offset_;
  } else if (setup_.frame_step_from_samples && have_sample_) {
    const std::int64_t ahead = (info.trigger_stamp - sample_stamp_ + setup_.period / 2).count();
    const std::int64_t period = setup_.period.count();
    j = sample_step_ + (ahead >= 0 ? ahead / period : -((-ahead + period - 1) / period));
  }
  record.frame_step = j;
  control::Pose camera;
  mark(Stage::kJoints);
  const bool have_pose =
      camera_module_.camera_pose_at_rt(history_, info.trigger_stamp, params, camera);
  mark(Stage::kCameraModule);
  if (!have_pose) {
    record.rows_failed = setup_.upper.lookahead_steps + 1;
    return;
  }
  const vision::Intrinsics& in = setup_.intrinsics;
  if (motion_ == Motion::kTrack) {
    upper_.plan_rt(j, camera, params, rows_);  // eq. 8
    if (setup_.intrinsics.line_time_s != 0.0) {
      plan_rows_at_their_instants_rt(info, params, camera);
    }
  } else {
    // Holding or in the test motion only the middle row is read (paper sec. 2.1), searched
    // around where the line was last seen.
    rows_.count = 1;
    rows_.eta[0] = in.eta_of(in.cy_px);
    rows_.xi[0] = last_column_[0] >= 0.0 ? in.xi_of(last_column_[0]) : 0.0;
    rows_.valid[0] = true;
    if (!in.distortion.none() && last_column_[0] >= 0.0) {
      // Through a lens: the ideal point of that pixel of the middle row (read back exactly).
      rows_.valid[0] = in.normalised_of(last_column_[0], in.cy_px, rows_.xi[0], rows_.eta[0]);
    }
  }
  mark(Stage::kUpperLevel);
  const bool lens = !in.distortion.none();
  // Each row's measurement first, then the frame's width gate, then their use.
  constexpr std::size_t kRows = control::kMaxLookahead + 1;
  std::array<vision::RowStatus, kRows> status{};
  std::array<double, kRows> column{};
  std::array<double, kRows> width{};
  std::array<double, kRows> image_row{};
  for (std::size_t i = 0; i < rows_.count; ++i) {
    // The planned point's pixel through the lens: its row is read, searched around its column.
    double predicted = 0.0;
    double row = 0.0;
    in.pixel_of(rows_.xi[i], rows_.eta[i], predicted, row);
    image_row[i] = row;
    // Range-check before the cast: eta can be huge (or NaN) for a point far outside the view.
    const bool in_range = std::isfinite(row) && row >= 0.0 && row < in.height_px;
    const int r0 = in_range ? static_cast<int>(std::floor(row)) : -1;
    status[i] = vision::RowStatus::kOutsideImage;
    if (rows_.valid[i] && r0 >= 0 && r0 + 1 < info.height) {
      std::array<vision::RowMeasurement, 2> m{};
      // Only the search window is asked for (a camera that renders on demand renders that).
      const vision::LineExtractor::Window win = extractor_.window(info.width, predicted);
      for (int k = 0; k < 2; ++k) {
        const auto pixels = drivers_.camera.row_part_rt(r0 + k, win.first, win.last + 1);
        m[static_cast<std::size_t>(k)] = extractor_.measure_rt(pixels, predicted);
        if (m[static_cast<std::size_t>(k)].status != vision::RowStatus::kOk) {
          // One retry over the widened window (the prediction may be off after a jump).
          // (A negative column would ask for the whole row: a point left of the image.)
          const double from = std::max(predicted, 0.0);
          const vision::LineExtractor::Window wide = retry_extractor_.window(info.width, from);
          m[static_cast<std::size_t>(k)] = retry_extractor_.measure_rt(
              drivers_.camera.row_part_rt(r0 + k, wide.first, wide.last + 1), from);
        }
      }
      status[i] = m[0].status != vision::RowStatus::kOk ? m[0].status : m[1].status;
      const double w = row - r0;
      column[i] = (1.0 - w) * m[0].column_px + w * m[1].column_px;
      width[i] = (1.0 - w) * m[0].width_px + w * m[1].width_px;
    }
  }
  // The frame's width gate (vision/width_gate.hpp).
  static_assert(kRows <= vision::kMaxGatedRows);
  // A frame whose own median is not to be trusted (too few measured rows, another cable in
  // view) is judged by the last clean tracking frame's (the cable's width in the image changes
  // little in a few periods).
  const bool tracking = motion_ == Motion::kTrack;
  const double median = vision::gate_widths_rt(
      std::span<vision::RowStatus>(status.data(), rows_.count),
      std::span<const double>(width.data(), rows_.count), extractor_.config().max_width_deviation,
      tracking ? width_reference_ : 0.0);
  if (tracking && median > 0.0) {
    width_reference_ = median;
  }
  for (std::size_t i = 0; i < rows_.count; ++i) {
    // Through the pinhole eta stays the planned (fractional) row; through a lens the measured
    // pixel is undistorted as a whole (the row's eta varies along it).
    if (status[i] == vision::RowStatus::kOk && lens &&
        !in.normalised_of(column[i], image_row[i], rows_.xi[i], rows_.eta[i])) {
      status[i] = vision::RowStatus::kOutsideImage;  // beyond where the lens model inverts
    }
    if (status[i] == vision::RowStatus::kOk && !lens) {
      rows_.xi[i] = in.xi_of(column[i]);
    }
    // A rolling shutter: the row was exposed at its own instant. Its point on the plane is
    // placed from the camera's pose then (eq. 8 at the row's time) and handed on as the frame's
    // pose sees it, so that the upper level, the adaptation and the record keep one pose per
    // frame. (The scale dm then acts about the frame's camera instead of the row's: off by dm
    // times the camera's motion between the two, 12 um for 0.3 % and 4 mm.)
    if (status[i] == vision::RowStatus::kOk && in.line_time_s != 0.0 &&
        in.row_time_offset(image_row[i]).count() != 0) {
      control::CalibrationParams unscaled = params;
      unscaled.scale_error = 0.0;
      control::Pose at_row;
      control::Vec3 on_plane;
      if (!pose_at_row_rt(info, image_row[i], params, at_row) ||
          !camera_module_.line_point_rt(at_row, rows_.xi[i], rows_.eta[i], unscaled, on_plane) ||
          !camera_module_.project_rt(camera, camera_module_.work_frame() * on_plane, params,
                                     rows_.xi[i], rows_.eta[i])) {
        status[i] = vision::RowStatus::kOutsideImage;  // no pose for that instant
      }
    }
    ++record.row_status[static_cast<std::size_t>(status[i])];
    rows_.valid[i] = status[i] == vision::RowStatus::kOk;
    if (rows_.valid[i]) {
      last_column_[i] = column[i];
      ++record.rows_ok;
    } else {
      ++record.rows_failed;
    }
  }
  record.measured_pixel_error_px =
      rows_.valid[0] ? last_column_[0] - in.cx_px : std::numeric_limits<double>::quiet_NaN();
  record.rows = rows_;
  mark(Stage::kVision);
  if (motion_ == Motion::kTrack) {
    upper_.update_rt(j, camera, rows_, params);
  }
  mark(Stage::kUpperLevel);
}

CycleRecord Cycle::step_rt(std::int64_t tick, const control::CalibrationParams& params) noexcept {
  if (stage_times_ != nullptr) {
    stage_times_->ns.fill(0);
    stage_mark_ = std::chrono::steady_clock::now();
  }
  CycleRecord record;
  drivers::JointSample sample;
  record.robot_status = drivers_.robot.read_joints_rt(sample);
  const bool reported = record.robot_status != drivers::DriverStatus::kFault &&
                        (sample.drives_moved_on || (robot_held_ && sample.has_demand));
  if (silent_slots_ > 0) {
    // The robot held through steps it sent nothing for: the plan waits for it (the limiter
    // does not restart; the robot's report, once it comes, says where it stands).
    step_offset_ += silent_slots_;
    epoch_ += silent_slots_ * setup_.period;
    silent_slots_ = 0;
  }
  if (robot_held_) {
    // Skipped slots: a robot that held its last setpoint pauses the plan by the held time
    // (its epoch moves), the limiter restarts from rest. A robot that reports its own setpoint
    // state (CiA 402 drives running their missing-setpoint reaction) moved on meanwhile: the
    // plan pauses only by the slots it did not advance along its path.
    const std::int64_t advanced =
        reported ? std::clamp<std::int64_t>(std::llround(sample.moved_periods), 0, held_slots_) : 0;
    const std::int64_t held = held_slots_ - advanced;
    step_offset_ += held;
    epoch_ += held * setup_.period;
    limiter_.robot_held_rt();
    robot_held_ = false;
    held_slots_ = 0;
  }
  if (reported) {
    // The limiter continues from the state the drives report, so this setpoint is no jump for
    // them.
    limiter_.resume_rt(to_vector(sample.demand_position), to_vector(sample.demand_velocity));
  }
  const std::int64_t step = tick - step_offset_;
  record.tick = tick;
  record.step = step;
  record.run_id = run_id_;
  record.stamp = epoch_ + step * setup_.period;
  record.params_version = params.version;
  record.motion = motion_;
  record.measured_pixel_error_px = std::numeric_limits<double>::quiet_NaN();

  if (record.robot_status == drivers::DriverStatus::kOk) {
    record.q_measured = to_vector(sample.position);
    record.stamp = sample.stamp;  // the driver's stamp on CLOCK_MONOTONIC
    history_.push_rt(sample.stamp, record.q_measured);
    have_sample_ = true;
    sample_stamp_ = sample.stamp;
    sample_step_ = step;
  } else {
    record.q_measured = limiter_.last();
  }

  drivers::FrameInfo info;
  if (drivers_.camera.try_take_frame_rt(info) == drivers::DriverStatus::kOk) {
    measure_frame_rt(info, params, record);
  }
  mark(Stage::kJoints);
  if (vision_restart_) {
    last_vision_step_ = step;
    vision_restart_ = false;
    vision_seen_ = false;
  }
  if (record.frame && record.rows_ok > 0) {
    last_vision_step_ = step;
    vision_seen_ = true;
  }
  // Without frames the upper level follows the look-ahead points of the last good one; once
  // they run out the loop has nothing left to follow.
  // The limits count frames: steps on the camera's grid.
  const auto missing_frames = static_cast<std::int64_t>(
      vision_seen_ ? setup_.max_missing_frames : setup_.max_missing_first_frames);
  record.vision_lost =
      motion_ == Motion::kTrack &&
      step - last_vision_step_ >
          missing_frames * static_cast<std::int64_t>(std::max<std::size_t>(setup_.upper.stride, 1));

  if (setup_.time_scaling && motion_ == Motion::kTrack) {
    // Time scaling: the envelope from the committed end to the newest seen point, then the
    // steps up to step + horizon committed under it.
    envelope_.update_rt(plan_.config(), upper_, kinematics_, limits_, past_desired_[0],
                        plan_.along_rt(plan_.committed_step()));
    plan_.advance_rt(step, envelope_);
    mark(Stage::kUpperLevel);
  }
  // Desired joints for steps tick .. tick + H (IK of the desired flange poses, each seeded by
  // its predecessor so the branch stays continuous), and the past desired for the filter.
  const std::size_t h = horizon();
  control::JointVector seed = past_desired_[0];
  for (std::size_t i = 0; i <= h; ++i) {
    control::JointVector q;
    const control::Pose flange = desired_flange_rt(step + static_cast<std::int64_t>(i));
    mark(Stage::kUpperLevel);
    // The nearest solution may be another branch (e.g. a wrist flip) when the current one left
    // the limits: a step no joint could make in two periods is treated as a failure too.
    const bool ok =
        kinematics_.inverse_nearest_rt(flange, seed, limits_, q) == control::IkResult::kOk &&
        ((q - seed).cwiseAbs().array() <= 2.0 * period_s_ * limits_.velocity_max.array() + 1e-6)
            .all();
    if (!ok) {
      q = seed;  // hold: never jump to another branch or outside the limits
      record.ik_failed = true;
    }
    window_.at(static_cast<std::ptrdiff_t>(i)) = q;
    seed = q;
    mark(Stage::kKinematics);
  }
  for (std::size_t m = 1; m <= setup_.feedforward.past_taps; ++m) {
    window_.at(-static_cast<std::ptrdiff_t>(m)) = past_desired_[m - 1];
  }
  record.q_desired = window_.at(0);

  const control::JointVector target =
      setup_.feedforward_enabled ? control::apply_feedforward_rt(setup_.feedforward, window_)
                                 : window_.at(0);
  mark(Stage::kFeedforward);
  record.q_command = limiter_.apply_rt(target, record.limits);

  drivers::JointSetpoint setpoint;
  setpoint.stamp = record.stamp;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    setpoint.position[j] = record.q_command[static_cast<Eigen::Index>(j)];
  }
  drivers_.robot.send_setpoint_rt(setpoint);

  for (std::size_t m = past_desired_.size() - 1; m > 0; --m) {
    past_desired_[m] = past_desired_[m - 1];
  }
  past_desired_[0] = record.q_desired;
  mark(Stage::kLimiter);
  return record;
}

}  // namespace linetrack::rt
