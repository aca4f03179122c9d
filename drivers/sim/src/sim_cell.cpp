#include "linetrack/drivers/sim/sim_cell.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "linetrack/rt/triple_buffer.hpp"

namespace linetrack::drivers::sim {
namespace {
double seconds(std::chrono::nanoseconds t) { return static_cast<double>(t.count()) * 1e-9; }
std::chrono::nanoseconds from_seconds(double s) {
  return std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(s * 1e9)));
}
}  // namespace

class SimCell::Robot final : public RobotInterface {
 public:
  explicit Robot(SimCell& cell) : cell_(cell) {}
  DriverStatus read_joints_rt(JointSample& sample) noexcept override {
    sample.stamp = cell_.epoch_ + cell_.tick_ * cell_.config_.period;
    for (std::size_t j = 0; j < kJoints; ++j) {
      sample.position[j] = cell_.encoder_[static_cast<Eigen::Index>(j)];
    }
    if (!cell_.external_) {
      // The joint controller reports the setpoint it follows (as a vendor controller reports
      // its commanded axis positions): after cycles without the loop's setpoint, where its own
      // reaction took it.
      sample.has_demand = true;
      sample.drives_moved_on = cell_.moved_on_;
      sample.moved_periods = cell_.moved_periods_;
      for (std::size_t j = 0; j < kJoints; ++j) {
        sample.demand_position[j] = cell_.last_cmd_[static_cast<Eigen::Index>(j)];
        sample.demand_velocity[j] = cell_.last_cmd_velocity_[static_cast<Eigen::Index>(j)];
      }
      cell_.moved_on_ = false;
      cell_.moved_periods_ = 0.0;
    }
    return DriverStatus::kOk;
  }
  DriverStatus send_setpoint_rt(const JointSetpoint& setpoint) noexcept override {
    for (std::size_t j = 0; j < kJoints; ++j) {
      cell_.setpoint_[static_cast<Eigen::Index>(j)] = setpoint.position[j];
    }
    cell_.setpoint_this_cycle_ = true;
    return DriverStatus::kOk;
  }

 private:
  SimCell& cell_;
};

class SimCell::CameraImpl final : public Camera {
 public:
  explicit CameraImpl(SimCell& cell) : cell_(cell) {}
  DriverStatus try_take_frame_rt(FrameInfo& info) noexcept override {
    if (cell_.config_.camera_fault_from >= 0 && cell_.tick_ >= cell_.config_.camera_fault_from) {
      return DriverStatus::kFault;  // injected: the driver gave up
    }
    if (cell_.trigger_ != nullptr) {
      return take_triggered_rt(info);
    }
    const auto latency = static_cast<std::int64_t>(cell_.config_.latency_steps);
    const auto every =
        static_cast<std::int64_t>(std::max<std::size_t>(cell_.config_.every_cycles, 1));
    // The newest frame triggered at least `latency` cycles ago, on the camera's grid.
    const std::int64_t since = cell_.tick_ - latency;
    const std::int64_t newest = since < 0 ? -1 : since - since % every;
    if (newest < 0 || newest <= cell_.last_frame_offered_) {
      return DriverStatus::kNoData;
    }
    cell_.last_frame_offered_ = newest;
    const SimCellConfig& c = cell_.config_;
    if (c.drop_frames_from >= 0 && newest >= c.drop_frames_from &&
        newest < c.drop_frames_from + c.drop_frames) {
      ++cell_.stats_.frames_dropped;
      return DriverStatus::kNoData;  // lost on the way: the loop never sees it
    }
    if (!cell_.exposure_known_rt(cell_.exposure_centre(newest))) {
      // The cell knows where the arm was only from its history (an external robot: its
      // samples). An exposure beyond the newest sample (a true time offset near the camera's
      // latency, or the loop skipped slots and the drives moved on by their own reaction): the
      // cell cannot render what the camera saw; the frame is not delivered (counted), never
      // rendered at a pose clamped to the newest sample.
      ++cell_.stats_.frames_unknown_pose;
      return DriverStatus::kNoData;
    }
    cell_.take_frame_rt(static_cast<std::uint64_t>(newest), cell_.exposure_centre(newest));
    info.frame_id = static_cast<std::uint64_t>(newest);
    info.trigger_stamp = cell_.epoch_ + newest * cell_.config_.period;
    info.width = cell_.config_.intrinsics.width_px;
    info.height = cell_.config_.intrinsics.height_px;
    return DriverStatus::kOk;
  }
  std::span<const std::uint8_t> row_rt(int row) noexcept override {
    return row_part_rt(row, 0, cell_.config_.intrinsics.width_px);
  }
  /// Renders what of [begin, end) is not rendered yet: the row's rendered columns stay one
  /// interval (the hull of the requests), each pixel as a whole-row render gives it.
  std::span<const std::uint8_t> row_part_rt(int row, int begin, int end) noexcept override {
    const int w = cell_.config_.intrinsics.width_px;
    if (cell_.frame_taken_tick_ < 0 || row < 0 || row >= cell_.config_.intrinsics.height_px) {
      return {};
    }
    const auto r = static_cast<std::size_t>(row);
    std::span<std::uint8_t> pixels(cell_.image_.data() + r * static_cast<std::size_t>(w),
                                   static_cast<std::size_t>(w));
    const int b = std::clamp(begin, 0, w);
    const int e = std::clamp(end, b, w);
    int& lo = cell_.row_lo_[r];
    int& hi = cell_.row_hi_[r];
    if (b >= e || (b >= lo && e <= hi)) {
      return pixels;
    }
    const ExposurePoses& poses = cell_.row_exposure_rt(row);
    if (lo == hi) {
      cell_.renderer_.render_row_rt(poses, cell_.frame_id_, row, pixels, b, e);
      ++cell_.stats_.rows_rendered;
      cell_.stats_.pixels_rendered += static_cast<std::uint64_t>(e - b);
      lo = b;
      hi = e;
      return pixels;
    }
    if (b < lo) {
      cell_.renderer_.render_row_rt(poses, cell_.frame_id_, row, pixels, b, lo);
      cell_.stats_.pixels_rendered += static_cast<std::uint64_t>(lo - b);
    }
    if (e > hi) {
      cell_.renderer_.render_row_rt(poses, cell_.frame_id_, row, pixels, hi, e);
      cell_.stats_.pixels_rendered += static_cast<std::uint64_t>(e - hi);
    }
    lo = std::min(lo, b);
    hi = std::max(hi, e);
    return pixels;
  }

 private:
  /// A frame per pulse of the trigger: exposed at the pulse's exposure instant (its strobe edge,
  /// else the pulse) plus the true time offset, there latency_steps periods after the pulse,
  /// stamped with the exposure instant. The newest due pulse wins (the loop takes one frame a
  /// cycle); the older ones due with it are counted as overwritten.
  DriverStatus take_triggered_rt(FrameInfo& info) noexcept {
    TriggerEvent e;
    while (cell_.pending_count_ < kPending && cell_.trigger_->try_take_rt(e) == DriverStatus::kOk) {
      cell_.pending_[(cell_.pending_head_ + cell_.pending_count_) % kPending] = e;
      ++cell_.pending_count_;
    }
    const std::chrono::nanoseconds now = cell_.epoch_ + cell_.tick_ * cell_.config_.period;
    const std::chrono::nanoseconds latency =
        static_cast<std::int64_t>(cell_.config_.latency_steps) * cell_.config_.period;
    bool have = false;
    TriggerEvent due;
    while (cell_.pending_count_ > 0 && cell_.pending_[cell_.pending_head_].fired + latency <= now) {
      cell_.stats_.frames_overwritten += have ? 1 : 0;
      due = cell_.pending_[cell_.pending_head_];
      have = true;
      cell_.pending_head_ = (cell_.pending_head_ + 1) % kPending;
      --cell_.pending_count_;
    }
    if (!have) {
      return DriverStatus::kNoData;
    }
    const SimCellConfig& c = cell_.config_;
    if (c.drop_frames_from >= 0 && due.tick >= c.drop_frames_from &&
        due.tick < c.drop_frames_from + c.drop_frames) {
      ++cell_.stats_.frames_dropped;
      return DriverStatus::kNoData;
    }
    const std::chrono::nanoseconds centre =
        due.exposure() - cell_.epoch_ + from_seconds(c.truth.time_offset_s);
    if (!cell_.exposure_known_rt(centre)) {
      ++cell_.stats_.frames_unknown_pose;
      return DriverStatus::kNoData;
    }
    cell_.take_frame_rt(static_cast<std::uint64_t>(due.tick), centre);
    ++cell_.stats_.frames_triggered;
    info.frame_id = static_cast<std::uint64_t>(due.tick);
    info.trigger_stamp = due.exposure();
    info.trigger_tick = due.tick;
    cell_.last_pulse_ = due;
    info.width = c.intrinsics.width_px;
    info.height = c.intrinsics.height_px;
    return DriverStatus::kOk;
  }

  SimCell& cell_;
};

/// Where the true camera was at the newest kWindow history samples (substeps, or the external
/// robot's reports), handed to the camera thread newest-wins: the loop never waits, and a camera
/// thread that falls behind finds its instant gone instead of reading a stale pose.
struct SimCell::ExposureFeed {
  static constexpr std::size_t kWindow = 96;
  struct TimedPose {
    std::chrono::nanoseconds stamp{-1};
    control::Pose camera_in_work = control::Pose::Identity();
  };
  struct Window {
    std::array<TimedPose, kWindow> pose{};  // ring, oldest at head
    std::size_t head = 0;
    std::size_t size = 0;
  };
  rt::TripleBuffer<Window> buffer;
  Window window;  // producer's copy (loop thread)

  void clear() noexcept {
    window.head = 0;
    window.size = 0;
  }
  void push(std::chrono::nanoseconds stamp, const control::Pose& p) noexcept {
    window.pose[(window.head + window.size) % kWindow] = TimedPose{stamp, p};
    if (window.size < kWindow) {
      ++window.size;
    } else {
      window.head = (window.head + 1) % kWindow;
    }
  }
};

SimCell::SimCell(const SimCellConfig& config, const control::JointVector& initial_joints)
    : config_(config),
      kinematics_(config.dh),
      curve_(config.line_points),
      renderer_(curve_, config.intrinsics, config.render),
      encoder_rng_(config.seed ^ 0xE1C0DE5EEDULL),
      robot_(std::make_unique<Robot>(*this)),
      camera_(std::make_unique<CameraImpl>(*this)) {
  flange_to_camera_true_ =
      config_.mount.flange_to_camera *
      Eigen::AngleAxisd(config_.truth.optical_axis_rotation_rad, control::Vec3::UnitZ());
  // The true work plane lies farther from (or nearer to) the camera than nominal so that the
  // camera-to-plane distance is (1 + e) times the nominal one at the start pose.
  const control::Pose cam_nominal = config_.work_frame.inverse() *
                                    kinematics_.forward_rt(initial_joints) *
                                    config_.mount.flange_to_camera;
  const double height = cam_nominal.translation().z();
  control::Pose true_work = config_.work_frame;
  true_work.translate(control::Vec3(0.0, 0.0, -config_.truth.scale_error * height));
  base_to_true_work_ = true_work.inverse();

  const double period_s = seconds(config_.period);
  arm_ = make_arm(config_.arm_model, config_.joints, config_.mujoco, period_s, config_.substeps);
  history_.resize(config_.substeps * (config_.latency_steps + config_.every_cycles + 4) + 2);
  image_.assign(static_cast<std::size_t>(config_.intrinsics.width_px) *
                    static_cast<std::size_t>(config_.intrinsics.height_px),
                0U);
  row_lo_.assign(static_cast<std::size_t>(config_.intrinsics.height_px), 0);
  row_hi_.assign(static_cast<std::size_t>(config_.intrinsics.height_px), 0);
  exposure_.count = std::clamp<std::size_t>(config_.motion_blur_samples, 1, kMaxMotionSamples);
  restart(initial_joints);
}

SimCell::~SimCell() = default;

RobotInterface& SimCell::robot() noexcept { return *robot_; }
Camera& SimCell::camera() noexcept { return *camera_; }

void SimCell::reseed(std::uint64_t seed) {
  config_.seed = seed;
  renderer_.reseed(seed);
}

void SimCell::restart(const control::JointVector& q) noexcept {
  tick_ = 0;
  pending_head_ = 0;
  pending_count_ = 0;
  arm_->reset(q);
  history_head_ = 0;
  history_size_ = 0;
  // The links where the arm put them (an elastic gear sags under gravity), the encoders at q.
  history_[history_head_] = Sample{std::chrono::nanoseconds(0), arm_->link_position()};
  history_head_ = 1;
  history_size_ = 1;
  encoder_rng_.seed(config_.seed ^ 0xE1C0DE5EEDULL);
  encoder_ = q;
  setpoint_ = q;
  last_cmd_ = q;
  last_cmd_velocity_.setZero();
  setpoint_this_cycle_ = false;
  missing_in_row_ = 0;
  moved_on_ = false;
  moved_periods_ = 0.0;
  frame_taken_tick_ = -1;
  last_frame_offered_ = -1;
  stats_ = SimCellStats{};
  published_until_ = std::chrono::nanoseconds(-1);
  if (feed_) {
    feed_->clear();
    publish_exposures_rt();
  }
}

void SimCell::enable_exposure_feed() {
  feed_ = std::make_unique<ExposureFeed>();
  restart(true_joints());
}

DriverStatus SimCell::try_exposure(std::chrono::nanoseconds centre, ExposurePoses& out) noexcept {
  if (!feed_) {
    return DriverStatus::kFault;
  }
  (void)feed_->buffer.try_take_rt();
  const ExposureFeed::Window& w = feed_->buffer.front();
  if (w.size < 2) {
    return DriverStatus::kNoData;
  }
  const auto at = [&](std::size_t i) -> const ExposureFeed::TimedPose& {
    return w.pose[(w.head + i) % ExposureFeed::kWindow];
  };
  const std::chrono::nanoseconds half = from_seconds(0.5 * config_.exposure_s);
  if (at(w.size - 1).stamp < centre + half) {
    return DriverStatus::kNoData;  // the arm has not been there yet
  }
  if (at(0).stamp > centre - half) {
    return DriverStatus::kFault;
  }
  out.count = exposure_.count;
  const std::size_t m = out.count;
  std::size_t i = 1;
  for (std::size_t s = 0; s < m; ++s) {
    const double frac =
        m == 1 ? 0.0 : (static_cast<double>(s) + 0.5) / static_cast<double>(m) - 0.5;
    const std::chrono::nanoseconds t = centre + from_seconds(frac * config_.exposure_s);
    while (i + 1 < w.size && at(i).stamp < t) {
      ++i;
    }
    const ExposureFeed::TimedPose& a = at(i - 1);
    const ExposureFeed::TimedPose& b = at(i);
    const double u = std::clamp(seconds(t - a.stamp) / seconds(b.stamp - a.stamp), 0.0, 1.0);
    const Eigen::Quaterniond qa(a.camera_in_work.rotation());
    const Eigen::Quaterniond qb(b.camera_in_work.rotation());
    control::Pose p = control::Pose::Identity();
    p.linear() = qa.slerp(u, qb).toRotationMatrix();
    p.translation() =
        (1.0 - u) * a.camera_in_work.translation() + u * b.camera_in_work.translation();
    out.camera_in_work[s] = p;
  }
  return DriverStatus::kOk;
}

void SimCell::publish_exposures_rt() noexcept {
  if (!feed_) {
    return;
  }
  const std::size_t n = history_.size();
  bool any = false;
  for (std::size_t i = 0; i < history_size_; ++i) {
    const Sample& h = history_[(history_head_ + n - history_size_ + i) % n];
    if (h.stamp > published_until_) {
      feed_->push(h.stamp,
                  base_to_true_work_ * kinematics_.forward_rt(h.q) * flange_to_camera_true_);
      published_until_ = h.stamp;
      any = true;
    }
  }
  if (any) {
    feed_->buffer.back() = feed_->window;
    (void)feed_->buffer.publish();
  }
}

void SimCell::check_limits_rt(const control::JointVector& u) noexcept {
  const double t = seconds(config_.period);
  const auto& lim = config_.limits;
  constexpr double kTol = 1e-9;
  for (Eigen::Index j = 0; j < static_cast<Eigen::Index>(control::kJoints); ++j) {
    if (!std::isfinite(u[j]) || u[j] < lim.position_min[j] - kTol ||
        u[j] > lim.position_max[j] + kTol) {
      ++stats_.position_limit_violations;
    }
    // restart() leaves the cell at rest, so even the first setpoint is checked.
    const double v = (u[j] - last_cmd_[j]) / t;
    if (std::abs(v) > lim.velocity_max[j] * (1.0 + kTol) + kTol) {
      ++stats_.velocity_limit_violations;
    }
    if (std::abs(v - last_cmd_velocity_[j]) / t > lim.acceleration_max[j] * (1.0 + 1e-6) + 1e-6) {
      ++stats_.acceleration_limit_violations;
    }
    last_cmd_velocity_[j] = v;
  }
  last_cmd_ = u;
}

void SimCell::external_sample_rt(std::chrono::nanoseconds stamp,
                                 const control::JointVector& q) noexcept {
  const std::chrono::nanoseconds t = stamp - epoch_;
  const Sample& last = history_[(history_head_ + history_.size() - 1) % history_.size()];
  if (t <= last.stamp) {
    return;  // histories only grow
  }
  history_[history_head_] = Sample{t, q};
  history_head_ = (history_head_ + 1) % history_.size();
  history_size_ = std::min(history_size_ + 1, history_.size());
  encoder_ = q;
  publish_exposures_rt();
}

void SimCell::external_setpoint_rt(const control::JointVector& u) noexcept {
  setpoint_ = u;
  setpoint_this_cycle_ = true;
}

void SimCell::external_resume_rt(const control::JointVector& q, const control::JointVector& v,
                                 bool moved_on) noexcept {
  if (moved_on || missed_since_check_) {
    last_cmd_ = q;
    last_cmd_velocity_ = v;
  }
}

void SimCell::setpoint_reaction_rt() noexcept {
  // No setpoint this cycle: continue the last one with its velocity for a few cycles, then brake
  // to rest path-synchronously (every joint at the same fraction of the speed the loss began
  // with, the fraction falling as fast as the most limited joint allows): the arm stays on the
  // line its joints were moving along. Within the limits by construction: not judged as the
  // loop's setpoints.
  ++stats_.missing_setpoints;
  ++missing_in_row_;
  const double t = seconds(config_.period);
  if (missing_in_row_ == 1) {
    loss_velocity_ = last_cmd_velocity_;
    speed_fraction_ = 1.0;
  }
  const bool extrapolate = missing_in_row_ <= config_.setpoint_loss_extrapolation;
  if (!extrapolate) {
    double step = 1.0;  // the largest fall of the fraction in one cycle no joint objects to
    for (Eigen::Index j = 0; j < static_cast<Eigen::Index>(control::kJoints); ++j) {
      if (loss_velocity_[j] != 0.0) {
        step = std::min(step, config_.limits.acceleration_max[j] * t / std::abs(loss_velocity_[j]));
      }
    }
    speed_fraction_ = std::max(0.0, speed_fraction_ - step);
  }
  for (Eigen::Index j = 0; j < static_cast<Eigen::Index>(control::kJoints); ++j) {
    // Never beyond the position limits: stop there.
    const double q = std::clamp(last_cmd_[j] + speed_fraction_ * loss_velocity_[j] * t,
                                config_.limits.position_min[j], config_.limits.position_max[j]);
    last_cmd_velocity_[j] = (q - last_cmd_[j]) / t;
    setpoint_[j] = q;
    last_cmd_[j] = q;
  }
  ++(extrapolate ? stats_.extrapolated_setpoints : stats_.braked_setpoints);
  moved_on_ = true;
  moved_periods_ += speed_fraction_;
}

void SimCell::advance_rt() noexcept {
  if (external_) {
    // The drives follow the setpoints; when none was sent (a skipped slot, or the stop after a
    // robot fault) they do what their own fault or timeout reaction says, checked by them.
    if (!setpoint_this_cycle_) {
      ++stats_.missing_setpoints;
      last_cmd_velocity_.setZero();  // they held: the next setpoint starts from rest
      missed_since_check_ = true;
    } else {
      check_limits_rt(setpoint_);
      missed_since_check_ = false;
    }
    setpoint_this_cycle_ = false;
    ++tick_;
    ++stats_.cycles;
    return;
  }
  if (setpoint_this_cycle_) {
    check_limits_rt(setpoint_);  // the loop's setpoint, judged from where the joints' went
    missing_in_row_ = 0;
  } else {
    setpoint_reaction_rt();
  }
  setpoint_this_cycle_ = false;
  arm_->command(setpoint_);
  arm_->begin_cycle();
  const std::chrono::nanoseconds t0 = tick_ * config_.period;
  for (std::size_t s = 1; s <= config_.substeps; ++s) {
    arm_->substep();
    const control::JointVector q = arm_->link_position();  // the truth: where the links are
    // Substep instants as tick x period split into integer parts: no summed doubles.
    const auto stamp = t0 + (config_.period * static_cast<std::int64_t>(s)) /
                                static_cast<std::int64_t>(config_.substeps);
    history_[history_head_] = Sample{stamp, q};
    history_head_ = (history_head_ + 1) % history_.size();
    history_size_ = std::min(history_size_ + 1, history_.size());
  }
  ++tick_;
  ++stats_.cycles;
  publish_exposures_rt();
  // Encoder: the motor side (an elastic gear's deflection is not seen), quantised to whole
  // counts plus a little noise.
  const double counts = config_.encoder_counts_per_rev / (2.0 * std::numbers::pi);
  const control::JointVector q = arm_->position();
  for (Eigen::Index j = 0; j < static_cast<Eigen::Index>(control::kJoints); ++j) {
    encoder_[j] = std::round(q[j] * counts) / counts +
                  config_.encoder_noise_rad * encoder_noise_(encoder_rng_);
  }
}

control::JointVector SimCell::joints_at(std::chrono::nanoseconds t) const noexcept {
  const std::size_t n = history_.size();
  const auto at = [&](std::size_t i) -> const Sample& {  // 0 = oldest
    return history_[(history_head_ + n - history_size_ + i) % n];
  };
  if (t <= at(0).stamp) {
    return at(0).q;
  }
  for (std::size_t i = history_size_ - 1; i > 0; --i) {
    const Sample& b = at(i);
    const Sample& a = at(i - 1);
    if (t >= a.stamp && t <= b.stamp) {
      const double w = seconds(t - a.stamp) / seconds(b.stamp - a.stamp);
      return a.q + w * (b.q - a.q);
    }
  }
  return at(history_size_ - 1).q;
}

control::Pose SimCell::camera_in_work_at(std::chrono::nanoseconds t) const noexcept {
  return base_to_true_work_ * kinematics_.forward_rt(joints_at(t)) * flange_to_camera_true_;
}

std::chrono::nanoseconds SimCell::exposure_centre(std::int64_t tick) const noexcept {
  return tick * config_.period + from_seconds(config_.truth.time_offset_s);
}

void SimCell::exposure_at_rt(std::chrono::nanoseconds centre, ExposurePoses& out) const noexcept {
  out.count = exposure_.count;
  const std::size_t m = out.count;
  for (std::size_t i = 0; i < m; ++i) {
    const double frac =
        m == 1 ? 0.0 : (static_cast<double>(i) + 0.5) / static_cast<double>(m) - 0.5;
    out.camera_in_work[i] = camera_in_work_at(centre + from_seconds(frac * config_.exposure_s));
  }
}

bool SimCell::exposure_known_rt(std::chrono::nanoseconds centre) const noexcept {
  if (history_size_ == 0) {
    return false;
  }
  // From the first row's exposure to the last's (a rolling shutter: the rows' own instants).
  const vision::Intrinsics& in = config_.intrinsics;
  const std::chrono::nanoseconds first = centre + in.row_time_offset(0.0);
  const std::chrono::nanoseconds last = centre + in.row_time_offset(in.height_px - 1.0);
  const std::chrono::nanoseconds half = from_seconds(0.5 * config_.exposure_s);
  const std::size_t n = history_.size();
  const auto at = [&](std::size_t i) -> const Sample& {  // 0 = oldest
    return history_[(history_head_ + n - history_size_ + i) % n];
  };
  if (at(history_size_ - 1).stamp < last + half) {
    return false;
  }
  // Between two samples the pose is interpolated: after slots the loop skipped (the robot's
  // packets were stale behind a newer one) that spans a few cycles, an approximation of the
  // arm's smooth motion there. Before the oldest sample the arm stood at its restart pose,
  // unless the ring has dropped older samples since.
  return at(0).stamp <= first - half || history_size_ < n;
}

const ExposurePoses& SimCell::row_exposure_rt(int row) noexcept {
  if (config_.intrinsics.line_time_s == 0.0) {
    return exposure_;
  }
  exposure_at_rt(frame_centre_ + config_.intrinsics.row_time_offset(row), row_exposure_);
  return row_exposure_;
}

void SimCell::take_frame_rt(std::uint64_t frame_id, std::chrono::nanoseconds centre) noexcept {
  frame_id_ = frame_id;
  frame_taken_tick_ = tick_;
  std::fill(row_lo_.begin(), row_lo_.end(), 0);
  std::fill(row_hi_.begin(), row_hi_.end(), 0);
  frame_centre_ = centre;
  exposure_at_rt(centre, exposure_);
}

control::JointVector SimCell::true_joints() const noexcept {
  return history_[(history_head_ + history_.size() - 1) % history_.size()].q;
}

control::Pose SimCell::true_tcp() const noexcept {
  return kinematics_.forward_rt(true_joints()) * config_.mount.flange_to_tcp;
}

control::Vec3 SimCell::true_tcp_in_work() const noexcept {
  return base_to_true_work_ * true_tcp().translation();
}

double SimCell::true_path_error_m() const noexcept {
  const control::Vec3 p = true_tcp_in_work();
  return curve_.signed_distance_rt(p.x(), p.y());
}

double SimCell::true_pixel_error_px() const noexcept {
  if (frame_taken_tick_ != tick_) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  const control::Pose mid =
      camera_in_work_at(static_cast<std::int64_t>(frame_id_) * config_.period +
                        from_seconds(config_.truth.time_offset_s));
  const double col = renderer_.line_column(mid, config_.intrinsics.cy_px);
  if (col < 0.0) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  return col - config_.intrinsics.cx_px;
}

}  // namespace linetrack::drivers::sim
