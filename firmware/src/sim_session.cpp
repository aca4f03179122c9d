#include "linetrack/firmware/sim_session.hpp"

#include <pthread.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <thread>

#include "camera_rig.hpp"
#include "linetrack/drivers/camera/aravis_camera.hpp"
#include "linetrack/drivers/clock.hpp"
#include "linetrack/drivers/sim/frame_renderer.hpp"
#include "linetrack/drivers/sim/gige_sim_camera.hpp"
#include "linetrack/drivers/trigger/gpiod_trigger.hpp"
#include "linetrack/drivers/trigger/sim_trigger.hpp"
#include "linetrack/firmware/service.hpp"
#include "linetrack/rt/loop_clock.hpp"
#include "trajectory_session.hpp"

namespace linetrack::firmware {

// The camera tap notes every row a cycle reads (rt/src/cycle.cpp: two image rows per look-ahead
// row, each retried once over a widened window): none may go unrecorded, or replay lacks it.
static_assert(drivers::kMaxRowsRead >= 4 * (control::kMaxLookahead + 1));

namespace {

double seconds(std::chrono::nanoseconds t) { return static_cast<double>(t.count()) * 1e-9; }

/// The loop's camera for a command that moves the arm by it. A real camera (not the cell
/// served through a real stack) does not see the simulated arm's cable: refused by name before
/// any camera is opened. (trigger-test moves nothing and needs no robot: it is not refused.)
std::unique_ptr<CameraRig> rig_for_motion(const AppConfig& c, drivers::sim::SimCell& cell,
                                          bool external_robot) {
  const bool real = (c.camera.kind == CameraKind::kAravis && !c.camera.serve_gige) ||
                    (c.camera.kind == CameraKind::kV4l2 && !c.camera.serve_v4l2);
  if (real && !external_robot) {
    throw ConfigError(
        c.file + ": camera.driver: a real camera does not see the simulated arm's cable: " +
        (c.camera.kind == CameraKind::kAravis
             ? "with robot.interface: sim, set sim.gige.serve: true (the cell served as a fake "
               "GigE Vision camera)"
             : "with robot.interface: sim, set sim.v4l2.serve: true (the cell written into a "
               "V4L2 output)"));
  }
  return make_camera_rig(c, cell);
}

// The end of a run: the command counts as at rest after this many cycles in a row in which no
// joint's command moved by more than kStillRad (5 micro-rad/s at 20 ms); a controlled stop that
// does not get there ends at kStopTimeout anyway (braking from full speed takes a fraction of a
// second within the acceleration limits).
constexpr std::int64_t kStillCycles = 5;
constexpr double kStillRad = 1e-7;
constexpr std::chrono::nanoseconds kStopTimeout = std::chrono::seconds(3);
// With time scaling a run ends this long after its plan stood at the path's end (the fixed
// profile's runs last the path plus 0.5 s).
constexpr std::chrono::nanoseconds kAfterPlanEnd = std::chrono::milliseconds(500);
// A robot interface in fault stops the drives by their own ramp (CANopen: quick stop); the loop
// runs on this long so that it does not shut the interface down in the middle of the ramp.
constexpr std::chrono::nanoseconds kDriveStopRamp = std::chrono::seconds(1);
// "completed": the path had ended and the arm stood by itself: every commanded joint speed below
// this (standing at the path's end, vision still corrects by a few mrad/s from frame to frame;
// the hold that ends the run freezes that).
constexpr double kRestSpeedRadS = 0.02;

control::JointVector to_joint_vector(const drivers::JointArray& a) noexcept {
  control::JointVector q;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    q[static_cast<Eigen::Index>(j)] = a[j];
  }
  return q;
}

rt::CycleSetup setup_of(const AppConfig& c) {
  rt::CycleSetup s = c.cycle;
  s.feedforward = load_feedforward(c);
  // Pulses on the robot's grid: a frame's step is found on the robot's clock (its samples).
  s.frame_step_from_samples = c.camera.triggered && c.robot_interface == RobotInterfaceKind::kRsi;
  return s;
}

}  // namespace

/// The simulated trigger's clock: the cell's time on the virtual clock (slot k begins at its
/// epoch + k x period), CLOCK_MONOTONIC on the wall clock.
class SimSession::TriggerClock final : public drivers::Clock {
 public:
  explicit TriggerClock(const drivers::sim::SimCell& cell) : cell_(cell) {}
  bool wall = false;
  [[nodiscard]] std::chrono::nanoseconds now() const noexcept override {
    return wall ? mono_.now() : cell_.cell_time();
  }

 private:
  const drivers::sim::SimCell& cell_;
  drivers::MonotonicClock mono_;
};

SimSession::SimSession(const AppConfig& config, const control::CalibrationParams& initial,
                       bool online, bool lockstep, drivers::RobotInterface* external_robot)
    : config_(config),
      setup_(setup_of(config)),
      q0_(start_joints(config)),
      cell_(config.sim, q0_),
      arm_feed_(external_robot, cell_),
      cameras_(rig_for_motion(config, cell_, external_robot != nullptr)),
      robot_tap_(external_robot != nullptr ? static_cast<drivers::RobotInterface&>(arm_feed_)
                                           : cell_.robot(),
                 io_),
      camera_tap_(loop_camera(), io_),
      cycle_(setup_, rt::CycleDrivers{robot_tap_, camera_tap_}),
      external_robot_(external_robot),
      fixed_(initial),
      lockstep_(lockstep) {
  cell_.set_external_robot(external_robot != nullptr);
  if (config.camera.triggered) {
    trigger_clock_ = std::make_unique<TriggerClock>(cell_);
    if (config.trigger.kind == TriggerKind::kGpiod) {
      trigger_ = std::make_unique<drivers::GpiodTrigger>(config.trigger.gpiod);
    } else {
      trigger_ = std::make_unique<drivers::SimTrigger>(config.trigger.sim, *trigger_clock_);
    }
    if (cameras_) {
      cameras_->tied->set_trigger(trigger_.get());  // the loop's camera takes the pulses
    } else {
      cell_.set_trigger(trigger_.get());
    }
  }
  const bool adapt_feedforward = config.adapt.feedforward.enabled && setup_.feedforward_enabled;
  if (online || adapt_feedforward) {
    adapt::AdaptationConfig ac = config_.adapt.adaptation;
    ac.online_rotation = online;  // the thread may run for the feedforward alone
    adaptation_ = std::make_unique<adapt::Adaptation>(setup_, ac, initial);
    thread_ = std::make_unique<adapt::AdaptationThread>(*adaptation_, 5);
  }
  calibration_online_ = online;
  if (adapt_feedforward) {
    feedforward_ = std::make_unique<adapt::FeedforwardAdaptation>(setup_.feedforward, setup_.period,
                                                                  config.adapt.feedforward);
    thread_->set_feedforward(feedforward_.get());
  }
}

SimSession::~SimSession() {
  if (trigger_) {
    trigger_->stop();
  }
  if (thread_) {
    thread_->stop();
  }
}

void SimSession::start_trigger(std::chrono::nanoseconds origin, bool wall) {
  if (!trigger_) {
    return;
  }
  trigger_->stop();
  trigger_clock_->wall = wall;
  trigger_origin_ = origin;
  camera_tap_.set_trigger_tick_base_rt(-config_.camera.pulse_slot_shift);
  trigger_->start(drivers::CycleGrid{origin, setup_.period, 0.0},
                  static_cast<std::int64_t>(config_.sim.every_cycles));
}

void SimSession::set_trigger_slot_base_rt(bool robot_grid,
                                          std::chrono::nanoseconds epoch) noexcept {
  // A loop thread that started late began on a later slot of the trigger's grid; pulses on the
  // robot's grid count from the loop's first wake.
  const std::int64_t base =
      robot_grid ? 0 : (epoch - trigger_origin_ + setup_.period / 2) / setup_.period;
  camera_tap_.set_trigger_tick_base_rt(base - config_.camera.pulse_slot_shift);
}

drivers::DriverStatus SimSession::ArmFeed::read_joints_rt(drivers::JointSample& sample) noexcept {
  const drivers::DriverStatus status = inner_->read_joints_rt(sample);
  if (status == drivers::DriverStatus::kOk) {
    cell_.external_sample_rt(sample.stamp, to_joint_vector(sample.position));
  }
  return status;
}

drivers::Camera& SimSession::loop_camera() noexcept {
  return cameras_ ? *cameras_->loop : cell_.camera();
}

void SimSession::require_own_camera(const char* what) const {
  if (cameras_) {
    throw ConfigError(config_.file + ": camera.driver: " +
                      (config_.camera.kind == CameraKind::kAravis ? "aravis" : "v4l2") +
                      " streams in real time: " + what +
                      " needs the simulated camera (camera.driver: sim) or run --realtime");
  }
}

void SimSession::camera_summary(RunSummary& summary, const PassState& st) const {
  if (!cameras_) {
    return;
  }
  CameraSummary c;
  if (cameras_->aravis) {
    c.driver = "aravis";
    c.device = config_.camera.aravis.device;
    c.stats = cameras_->aravis->stats();
    c.device_offset_ns = cameras_->aravis->device_offset_ns();
    c.device_offset_spread_ns = cameras_->aravis->device_offset_spread_ns();
  } else {
    c.driver = "v4l2";
    c.device = config_.camera.v4l2.device;
    c.stats = cameras_->v4l2->stats();
    c.description = cameras_->v4l2->description();
  }
  if (cameras_->server) {
    c.served = "gige";
    c.lost_ratio_injected = config_.camera.gige.lost_ratio;
    const drivers::sim::GigeSimCameraStats g = cameras_->server->stats();
    c.served_frames = g.frames;
    c.served_blank = g.blank;
    c.served_trigger_delay_mean_us = static_cast<double>(g.trigger_delay_mean.count()) * 1e-3;
    c.served_trigger_delay_max_us = static_cast<double>(g.trigger_delay_max.count()) * 1e-3;
    c.served_readout_delay_mean_us = static_cast<double>(g.readout_delay_mean.count()) * 1e-3;
    c.served_readout_delay_max_us = static_cast<double>(g.readout_delay_max.count()) * 1e-3;
    c.served_late = g.missed;
    c.served_wired = !config_.camera.gige.gpio_sim_dir.empty();
    c.served_triggers = g.triggers;
  }
  if (cameras_->v4l2_output) {
    c.served = "v4l2";
    const drivers::sim::V4l2SimOutputStats o = cameras_->v4l2_output->stats();
    c.served_frames = o.frames;
    c.served_blank = o.blank;
    c.served_late = o.late + o.no_buffer;
  }
  if (!c.served.empty()) {
    c.frames_misassociated = st.misassociated;
    c.frames_untagged = st.untagged;
  }
  if (cameras_->tied) {
    c.pulse_tie = cameras_->tied->stats();
  }
  summary.camera = c;
}

control::CalibrationParams SimSession::params() {
  return thread_ ? thread_->parameters().read_rt() : fixed_;
}

std::optional<adapt::RotationEstimate> SimSession::rotation() const {
  if (!adaptation_) {
    return std::nullopt;
  }
  return adaptation_->rotation();
}

void SimSession::push_record(const rt::CycleRecord& record) noexcept {
  if (!thread_) {
    return;
  }
  if (thread_->ring().try_push_rt(record)) {
    ++pushed_;
  } else {
    ++dropped_;
  }
  if (lockstep_) {
    // A stopped adaptation thread consumes nothing: the loop then just runs on.
    while (thread_->running() && thread_->consumed() < pushed_) {
      std::this_thread::yield();
    }
  }
}

control::JointVector SimSession::read_start() {
  return read_robot_joints(external_robot_ != nullptr ? *external_robot_ : cell_.robot());
}

void SimSession::note_event_rt(LoopEventKind kind, const control::JointVector& q,
                               std::chrono::nanoseconds epoch) noexcept {
  if (recorder_ != nullptr && pending_.events < kMaxEventsPerCycle) {
    pending_.event[pending_.events++] = LoopEvent{kind, q, epoch.count()};
  }
}

void SimSession::release_recorder() {
  // The recorder may drain this pass's cycles after the session is gone: it must not read the
  // adaptation's buffer by then.
  if (recorder_ != nullptr) {
    recorder_->set_estimates(nullptr);
  }
  recorder_ = nullptr;
}

void SimSession::begin_pass(PassState& st, Recorder* recorder) {
  recorder_ = recorder;
  if (recorder_ != nullptr && thread_) {
    recorder_->set_estimates(&thread_->estimates());
  }
  pending_.events = 0;
  st = PassState{};
  st.summary.feedforward = setup_.feedforward_enabled;
  cell_.restart(q0_);
  start_trigger(cell_.epoch(), false);  // the virtual clock's; a wall-clock run restarts it
  if (thread_) {
    thread_->start();  // no-op when running; started late so tests can set a hook first
    st.published_before = thread_->published();
    st.feedforward_published_before = thread_->feedforward_published();
    st.feedforward_windows_before = feedforward_ && lockstep_ ? feedforward_->windows().size() : 0;
  }
  st.dropped_before = dropped_;
  st.skip = std::chrono::nanoseconds(static_cast<std::int64_t>(config_.evaluation.skip_s * 1e9));
  const control::JointVector q = read_start();
  start_q_ = q;
  // A stop before the first cycle holds where the arm stands (and the first speed is from rest).
  st.last_command = q;
  cycle_.start_rt(q);
  note_event_rt(LoopEventKind::kStart, q);
}

void SimSession::skip_to_rt(std::int64_t tick, bool robot_silent) noexcept {
  // Slots skipped after an overrun: the robot went on without setpoints (the cell counts).
  if (cell_.tick() < tick) {
    const std::int64_t skipped = tick - cell_.tick();
    while (cell_.tick() < tick) {
      cell_.advance_rt();
    }
    cycle_.robot_held_rt(skipped);
    note_event_rt(LoopEventKind::kRobotHeld, control::JointVector::Zero(), skipped * setup_.period);
  }
  if (robot_silent) {
    cycle_.robot_silent_rt();
    note_event_rt(LoopEventKind::kRobotSilent, control::JointVector::Zero());
  }
}

rt::CycleRecord SimSession::step_once(std::int64_t k, PassState& st) noexcept {
  RunSummary& s = st.summary;
  s.stop_cycles += st.stopping ? 1 : 0;
  st.params = thread_ ? thread_->parameters().read_rt() : fixed_;
  if (feedforward_) {
    cycle_.use_feedforward_rt(thread_->feedforward().read_rt());
  }
  std::chrono::steady_clock::time_point t0;
  if (recorder_ != nullptr) {
    io_ = drivers::CycleIo{};
    const int stride = recorder_->frame_view_stride_rt();
    camera_tap_.set_frame_buffer_rt(recorder_->claim_frame_rt(), stride == 1, stride);
    t0 = std::chrono::steady_clock::now();
  }
  const rt::CycleRecord rec = cycle_.step_rt(k, st.params);
  if (external_robot_ != nullptr) {
    // The arm is real (here: the drives): the cell's camera sees it where the drives say.
    st.summary.robot_moved_on += io_.joints_read && io_.joints.drives_moved_on ? 1 : 0;
    if (io_.joints_read && (io_.joints.has_demand || io_.joints.drives_moved_on)) {
      // The setpoint is judged from the drives' own setpoint state (after a missed slot: where
      // their missing-setpoint reaction took them, or the last setpoint taken late).
      cell_.external_resume_rt(to_joint_vector(io_.joints.demand_position),
                               to_joint_vector(io_.joints.demand_velocity),
                               io_.joints.drives_moved_on);
    }
    if (io_.setpoint_sent && io_.setpoint_status == drivers::DriverStatus::kOk) {
      cell_.external_setpoint_rt(rec.q_command);
    }
  }
  // The loop's own work ends here (the truth below is the evaluation's).
  const std::chrono::steady_clock::time_point t1 =
      recorder_ != nullptr ? std::chrono::steady_clock::now() : t0;
  // Truth at the instant of this cycle's encoder sample, for evaluation only.
  st.path_mm = cell_.true_path_error_m() * 1e3;
  st.pixel_px = cell_.true_pixel_error_px();
  if (recorder_ != nullptr) {
    // The live view's truth, never the loop's input; evaluated as the summary does below.
    pending_.truth_path_error_mm = st.path_mm;
    pending_.truth_evaluated = rec.motion == rt::Motion::kTrack && in_evaluation_rt(rec.step, st);
    pending_.compute_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(t1 - t0).count();
    pending_.tick = k;
    pending_.params = st.params;
    pending_.feedforward_changed = cycle_.feedforward_version() != recorded_feedforward_version_;
    if (pending_.feedforward_changed) {
      pending_.feedforward = cycle_.feedforward();
      recorded_feedforward_version_ = cycle_.feedforward_version();
    }
    pending_.io = io_;
    pending_.pixels =
        io_.frame.status == drivers::DriverStatus::kOk && camera_tap_.frame_buffered();
    pending_.out = rec;
    recorder_->push_rt(pending_);
    pending_.events = 0;
  }
  // The taps set them again in the cycle that reads or sends (recorded above first: a
  // recording of a run with an external robot holds what the loop read from it).
  io_.joints_read = false;
  io_.setpoint_sent = false;
  cell_.advance_rt();
  push_record(rec);
  ++s.cycles;
  s.frames += rec.frame ? 1 : 0;
  // The joint sample's stamp. A tick without a sample (a cycle without the robot's packet) has
  // only the nominal stamp, off the robot's drifting grid by the drift so far (1000 ppm: half a
  // 4 ms period after 2 s): a frame used for it is not judged, not called misassociated.
  st.tick_stamps[static_cast<std::size_t>(rec.tick) % PassState::kTickStamps] = {
      rec.robot_status == drivers::DriverStatus::kOk ? rec.tick : -1, rec.stamp};
  if (rec.frame && trigger_ && !cameras_) {
    // The pulse that exposed the frame (the cell's truth) was planned for the instant of the
    // joint sample of the loop tick the frame was used for, plus the trigger's offset: the
    // pulse's numbering and the loop's agree in time, not only by label.
    const drivers::TriggerEvent& pulse = cell_.last_frame_pulse();
    const std::int64_t used = rec.frame_step + (rec.tick - rec.step);
    const PassState::TickStamp& sample =
        st.tick_stamps[static_cast<std::size_t>(std::max<std::int64_t>(used, 0)) %
                       PassState::kTickStamps];
    const std::chrono::nanoseconds offset = config_.trigger.kind == TriggerKind::kGpiod
                                                ? config_.trigger.gpiod.offset
                                                : config_.trigger.sim.offset;
    const std::chrono::nanoseconds apart = pulse.planned - offset - sample.stamp;
    if (used < 0 || sample.tick != used) {
      ++st.trigger_not_judged;  // no joint sample of that tick (skipped, or long ago)
    } else if (apart >= setup_.period / 2 || -apart >= setup_.period / 2) {
      ++st.trigger_misassociated;
    }
  }
  if (rec.frame && cameras_ && (cameras_->server || cameras_->v4l2_output)) {
    // Truth: the served frame says which tick its trigger came in.
    const std::int64_t tag = drivers::read_frame_tag(loop_camera().row_rt(0));
    st.untagged += tag < 0 ? 1 : 0;
    // The frame's step is on the plan's clock, the tag on the ticks': they differ by the slots
    // the robot held (rec.tick - rec.step), whose epoch shift the frame's step includes.
    st.misassociated += tag >= 0 && tag != rec.frame_step + (rec.tick - rec.step) ? 1 : 0;
  }
  if (rec.motion == rt::Motion::kTrack && !st.stopping) {
    if (st.last_frame_cycle >= 0) {
      s.max_frame_gap_cycles = std::max<std::uint64_t>(
          s.max_frame_gap_cycles, static_cast<std::uint64_t>(k - st.last_frame_cycle - 1));
    }
    if (rec.frame) {
      st.last_frame_cycle = k;
    }
  }
  if (rec.frame) {
    ++s.frame_age_steps[static_cast<std::size_t>(
        std::clamp<std::int64_t>(rec.step - rec.frame_step, 0, 3))];
  }
  s.rows_ok += rec.rows_ok;
  s.rows_failed += rec.rows_failed;
  for (std::size_t i = 0; i < vision::kRowStatusCount; ++i) {
    s.row_status[i] += rec.row_status[i];
  }
  s.setpoints_limited += rec.limits.any() ? 1 : 0;
  // The speed commanded in this cycle (the summary reports the last one) and whether the
  // command stands still: every end of a run waits for that.
  const double step_rad = (rec.q_command - st.last_command).cwiseAbs().maxCoeff();
  st.last_speed_rad_s = step_rad / seconds(setup_.period);
  st.still = step_rad < kStillRad ? st.still + 1 : 0;
  st.last_command = rec.q_command;
  st.step = rec.step;
  if (rec.vision_lost && !s.vision_lost) {
    // Nothing left to follow: a controlled stop; the callers run the cycle until it is at rest.
    s.vision_lost = true;
    s.vision_lost_step = rec.step;
    begin_stop_rt(st, k, RunEnd::kVisionLost);
  }
  // The taps hold this cycle's driver answers (every cycle reads, takes and sends once).
  // A fault stays: only its first cycle begins (or joins) the end.
  if (!st.robot_fault && (rec.robot_status == drivers::DriverStatus::kFault ||
                          io_.setpoint_status == drivers::DriverStatus::kFault)) {
    // The interface stops the drives itself (CANopen: quick stop, target held); the command
    // brakes as well, so that nothing the loop still sends could ask for a jump.
    st.robot_fault = true;
    begin_stop_rt(st, k, RunEnd::kRobotFault);
  }
  if (!st.driver_fault && io_.frame.status == drivers::DriverStatus::kFault) {
    // The camera's driver gave up: no frame will come; stop now rather than on the look-ahead.
    st.driver_fault = true;
    begin_stop_rt(st, k, RunEnd::kDriverFault);
  }
  s.ik_failures += rec.ik_failed ? 1 : 0;
  // The reference is timed by the plan's steps (they pause while the robot is held).
  const bool evaluate = rec.motion == rt::Motion::kTrack && in_evaluation_rt(rec.step, st);
  if (rec.motion == rt::Motion::kTrack && rec.step > moving_from_step()) {
    const double v =
        (cycle_.upper_level().along_rt(rec.step) - cycle_.upper_level().along_rt(rec.step - 1)) /
        seconds(setup_.period);
    if (v > 0.0) {
      st.sum_plan_speed += v;
      ++st.n_plan_speed;
      s.max_plan_speed_mps = std::max(s.max_plan_speed_mps, v);
    }
  }
  st.last_step = std::max(st.last_step, rec.step);
  if (setup_.time_scaling && !st.stopping && cycle_.speed_plan().ended_at() >= 0 &&
      (rec.step - cycle_.speed_plan().ended_at()) * setup_.period >= kAfterPlanEnd) {
    end_of_cycles_rt(st, k);  // the plan stands at the path's end: the run is over
  }
  if (evaluate) {
    ++s.cycles_evaluated;
    st.sum_path += std::abs(st.path_mm);
    st.sum_path2 += st.path_mm * st.path_mm;
    s.max_path_error_mm = std::max(s.max_path_error_mm, std::abs(st.path_mm));
    if (std::isfinite(st.pixel_px)) {
      st.sum_pixel += std::abs(st.pixel_px);
      ++st.n_pixel;
      s.max_pixel_error_px = std::max(s.max_pixel_error_px, std::abs(st.pixel_px));
    }
  }
  return rec;
}

std::int64_t SimSession::moving_from_step() const noexcept {
  if (setup_.time_scaling) {
    const std::int64_t m = cycle_.speed_plan().moving_from();
    return m >= 0 ? m : std::numeric_limits<std::int64_t>::max();
  }
  return std::llround(setup_.reference.start_delay_s / seconds(setup_.period));
}

std::int64_t SimSession::ended_step() const noexcept {
  if (setup_.time_scaling) {
    const std::int64_t e = cycle_.speed_plan().ended_at();
    return e >= 0 ? e : std::numeric_limits<std::int64_t>::max();
  }
  return (cycle_.reference().duration() + setup_.period - std::chrono::nanoseconds(1)) /
         setup_.period;
}

bool SimSession::in_evaluation_rt(std::int64_t step, const PassState& st) const noexcept {
  const control::ReferencePath& ref = cycle_.reference();
  if (config_.evaluation.whole_motion) {
    const std::int64_t from = moving_from_step();
    return from != std::numeric_limits<std::int64_t>::max() &&
           (step - from) * setup_.period >= st.skip && step <= ended_step();
  }
  if (!setup_.time_scaling) {
    const std::chrono::nanoseconds t = step * setup_.period;
    return ref.cruising_rt(t) && ref.cruising_rt(t - st.skip);
  }
  // Time scaling: the stretch of path the fixed profile at the set speed would cruise on (after
  // the same run-in), whatever the plan's speed there.
  const double along = cycle_.upper_level().along_rt(step);
  return along >= ref.cruise_from_m() + ref.peak_speed_mps() * seconds(st.skip) &&
         along < ref.cruise_to_m();
}

void SimSession::begin_stop_rt(PassState& st, std::int64_t k, RunEnd why) noexcept {
  RunSummary& s = st.summary;
  const std::int64_t ramp = why == RunEnd::kRobotFault ? kDriveStopRamp / setup_.period : 0;
  if (st.stopping) {
    // The brake is on already; a fault during the stop is what the run ended by.
    if (is_fault(why) && !is_fault(s.end)) {
      s.end = why;
    }
    st.stop_earliest = std::max(st.stop_earliest, k + ramp);
    st.stop_deadline = std::max(st.stop_deadline, st.stop_earliest);
    return;
  }
  st.stopping = true;
  s.end = why;
  s.end_tick = k;
  // Controlled stop: hold where the last setpoint was; the limiter brakes within the limits.
  cycle_.hold_rt(st.last_command);
  note_event_rt(LoopEventKind::kHold, st.last_command);
  st.stop_earliest = k + ramp;
  st.stop_deadline = std::max(k + kStopTimeout / setup_.period, st.stop_earliest);
}

void SimSession::end_of_cycles_rt(PassState& st, std::int64_t k) noexcept {
  // The reference is timed by the plan's steps (they pause while the robot is held).
  const bool path_ended =
      setup_.time_scaling
          ? cycle_.speed_plan().ended_at() >= 0 && st.step >= cycle_.speed_plan().ended_at()
          : st.step * setup_.period >= cycle_.reference().duration();
  begin_stop_rt(
      st, k,
      path_ended && st.last_speed_rad_s < kRestSpeedRadS ? RunEnd::kCompleted : RunEnd::kDuration);
}

bool SimSession::stop_done_rt(const PassState& st, std::int64_t k) noexcept {
  return st.stopping && k >= st.stop_earliest &&
         (st.still >= kStillCycles || k >= st.stop_deadline);
}

void SimSession::finish_pass(PassState& st, double wall_s) {
  RunSummary& s = st.summary;
  s.last_command_speed_rad_s = st.last_speed_rad_s;
  s.end_at_rest = st.still >= kStillCycles;
  s.fault = is_fault(s.end);
  s.simulated_s = static_cast<double>(cell_.tick()) * seconds(setup_.period);
  s.wall_s = wall_s;
  s.realtime_factor = s.wall_s > 0.0 ? s.simulated_s / s.wall_s : 0.0;
  if (trigger_) {
    s.trigger = trigger_->stats();
    s.trigger_frames_misassociated = st.trigger_misassociated;
    s.trigger_frames_not_judged = st.trigger_not_judged;
  }
  // The cell's truth is the camera's only where the camera sees the cell.
  const bool truth = !cameras_ || cameras_->server || cameras_->v4l2_output;
  s.path_error_measured = truth && s.cycles_evaluated > 0;
  {
    const std::int64_t from = moving_from_step();
    const std::int64_t to = ended_step();
    s.traverse_measured = from != std::numeric_limits<std::int64_t>::max() &&
                          to != std::numeric_limits<std::int64_t>::max() && st.last_step >= to;
    s.traverse_s =
        s.traverse_measured ? static_cast<double>(to - from) * seconds(setup_.period) : 0.0;
    s.mean_plan_speed_mps =
        st.n_plan_speed > 0 ? st.sum_plan_speed / static_cast<double>(st.n_plan_speed) : 0.0;
  }
  s.pixel_error_measured = truth && st.n_pixel > 0;
  if (s.cycles_evaluated > 0) {
    s.mean_path_error_mm = st.sum_path / static_cast<double>(s.cycles_evaluated);
    s.rms_path_error_mm = std::sqrt(st.sum_path2 / static_cast<double>(s.cycles_evaluated));
  }
  if (st.n_pixel > 0) {
    s.mean_pixel_error_px = st.sum_pixel / static_cast<double>(st.n_pixel);
  }
  s.sim = cell_.stats();
  s.params = this->params();
  if (feedforward_) {
    s.feedforward_adaptive = true;
    s.feedforward_version = cycle_.feedforward_version();
    s.feedforward_published = thread_->feedforward_published() - st.feedforward_published_before;
    s.feedforward_failed = thread_->feedforward_failed();
    if (lockstep_) {  // the thread idles between records: its state can be read
      s.feedforward_stats = feedforward_->stats();
      const auto& w = feedforward_->windows();  // this pass's
      s.feedforward_windows.assign(w.begin() + static_cast<std::ptrdiff_t>(std::min(
                                                   st.feedforward_windows_before, w.size())),
                                   w.end());
    }
  }
  if (thread_ && calibration_online_) {
    s.adapting = true;
    s.params_published = thread_->published() - st.published_before;
    s.records_dropped = dropped_ - st.dropped_before;
    if (lockstep_) {
      const adapt::RotationEstimate e = adaptation_->rotation();
      s.has_rotation = true;
      s.rotation_se_rad = e.se_rad;
      s.rotation_equations = e.equations;
      s.rotation_time_offset_s = e.time_offset_s;
      s.rotation_se_time_offset_s = e.se_time_offset_s;
    }
  }
}

std::int64_t SimSession::pass_cycles(const RunOptions& options) const {
  // With time scaling the plan's own end stops the run (0.5 s after it); this bounds a plan
  // held up below a third of the set speed (or of 0.5 m/s) on average.
  const double length = setup_.reference.end_m - setup_.reference.start_m;
  const double planned_s = setup_.time_scaling
                               ? setup_.reference.start_delay_s +
                                     3.0 * length / std::min(setup_.reference.speed_mps, 0.5) + 1.0
                               : seconds(cycle_.reference().duration()) + 0.5;
  const double duration_s = options.duration_s.value_or(planned_s);
  return static_cast<std::int64_t>(std::llround(duration_s / seconds(setup_.period)));
}

std::int64_t SimSession::stop_cycles() const { return kStopTimeout / setup_.period + 1; }

RunSummary SimSession::run_pass(const RunOptions& options) {
  require_own_camera("a run on the virtual clock");
  if (trigger_ && config_.trigger.kind == TriggerKind::kGpiod) {
    throw ConfigError(
        "camera.triggered with trigger.driver gpiod: a run on the virtual clock "
        "cannot fire GPIO pulses (use run --realtime)");
  }
  PassState st;
  begin_pass(st, options.recorder);
  const std::int64_t cycles = pass_cycles(options);
  std::ofstream csv;
  if (!options.csv_file.empty()) {
    csv.open(options.csv_file);
    if (!csv) {
      throw std::runtime_error(options.csv_file + ": cannot write the CSV file");
    }
    csv << "t_s,along_m,path_error_mm,pixel_error_px,measured_pixel_error_px,rows_ok,limited,"
           "time_offset_s,optical_axis_rotation_rad,scale_error";
    for (const char* name : {"q", "q_cmd", "q_des"}) {
      for (int j = 1; j <= 6; ++j) {
        csv << "," << name << j << "_rad";
      }
    }
    csv << "\n" << std::setprecision(9);
  }
  const auto t_start = std::chrono::steady_clock::now();
  for (std::int64_t k = 0;; ++k) {
    const rt::CycleRecord rec = step_once(k, st);
    if (csv.is_open()) {
      const std::chrono::nanoseconds t = k * setup_.period;
      const control::CalibrationParams& p = st.params;
      csv << seconds(t) << "," << cycle_.upper_level().along_rt(rec.step) << "," << st.path_mm
          << "," << st.pixel_px << "," << rec.measured_pixel_error_px << "," << rec.rows_ok << ","
          << (rec.limits.any() ? 1 : 0) << "," << p.time_offset_s << ","
          << p.optical_axis_rotation_rad << "," << p.scale_error;
      for (const auto* q : {&rec.q_measured, &rec.q_command, &rec.q_desired}) {
        for (Eigen::Index j = 0; j < 6; ++j) {
          csv << "," << (*q)[j];
        }
      }
      csv << "\n";
    }
    if (!st.stopping && k + 1 >= cycles) {
      end_of_cycles_rt(st, k);  // the last cycle of the run: brake instead of just ending
    }
    if (stop_done_rt(st, k)) {
      break;  // at rest (or the stop's deadline)
    }
  }
  finish_pass(st,
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count());
  release_recorder();
  return st.summary;
}

/// The loop body on the wall clock: one cycle per slot of the executive.
class RealtimeBody final : public rt::CycleBody {
 public:
  RealtimeBody(SimSession& session, SimSession::PassState& st, std::int64_t cycles,
               rt::LogRing& log, void (*hook)(bool), PassTrace* trace)
      : s_(session), st_(st), cycles_(cycles), log_(log), hook_(hook), trace_(trace) {
    dropped_seen_ = s_.dropped_;
  }

  void set_executive(const rt::Executive* e) noexcept { executive_ = e; }
  /// The robot that clocks the loop (RSI), if any: the trigger follows its grid.
  void set_cycle_source(const drivers::CycleSource* source) noexcept { source_ = source; }

  rt::CycleAction cycle_rt(std::int64_t tick, rt::StopRequest stop) noexcept override {
    if (hook_ != nullptr) {
      hook_(true);
    }
    if (source_ != nullptr && s_.trigger_) {
      // The pulses not yet fired keep their phase to the robot's joint samples.
      s_.trigger_->follow_rt(source_->cycle_grid());
    }
    if (!epoch_set_ && (s_.external_robot_ != nullptr || s_.cameras_ || s_.trigger_) &&
        executive_ != nullptr) {
      // A real robot or camera stamps on CLOCK_MONOTONIC: the cell and the cycle's step grid
      // start at the executive's slot 0 on the same clock.
      const std::chrono::nanoseconds epoch = executive_->start();
      s_.cell_.set_epoch(epoch);
      // A loop thread that started late began on a later slot of the trigger's grid; pulses on
      // the robot's grid count from the loop's first wake.
      s_.set_trigger_slot_base_rt(source_ != nullptr, epoch);
      if (s_.cameras_) {
        // A loop thread that started late began on a later slot than the cameras were started
        // for: seen under load in the target, every V4L2 frame then tied n slots off.
        s_.cameras_->set_epoch_rt(epoch);
      }
      s_.cycle_.start_rt(s_.start_q_, epoch);
      s_.note_event_rt(LoopEventKind::kStart, s_.start_q_, epoch);
    }
    epoch_set_ = true;
    s_.skip_to_rt(tick, executive_ != nullptr && executive_->source_event_missing());
    if (stop != rt::StopRequest::kNone) {
      // Asked again every cycle until kStop: the first request begins the controlled stop
      // (before this cycle, so it already brakes); an overrun fault during another stop is
      // what the run ended by.
      s_.begin_stop_rt(
          st_, tick,
          stop == rt::StopRequest::kOverrunFault ? RunEnd::kOverrunFault : RunEnd::kSignal);
    }
    const rt::CycleRecord rec = s_.step_once(tick, st_);
    if (trace_ != nullptr && trace_->count < trace_->points.size()) {
      const std::chrono::nanoseconds t = tick * s_.setup_.period;
      // The reference is timed by the plan's steps (they pause while the robot is held).
      trace_->points[trace_->count++] =
          TracePoint{seconds(t), s_.cycle_.upper_level().along_rt(rec.step), st_.path_mm,
                     st_.pixel_px, rec.measured_pixel_error_px};
    }
    if (rec.ik_failed) {
      (void)log_.try_push_rt(rt::LogRecord{tick, rt::LogEvent::kIkFailure, 0.0});
    }
    // Logged by the telemetry thread, rate-limited: they come every cycle when they come.
    if (rec.frame && rec.rows_failed > 0) {
      (void)log_.try_push_rt(
          rt::LogRecord{tick, rt::LogEvent::kRowsFailed, static_cast<double>(rec.rows_failed)});
    }
    if (s_.dropped_ != dropped_seen_) {
      dropped_seen_ = s_.dropped_;
      (void)log_.try_push_rt(
          rt::LogRecord{tick, rt::LogEvent::kRecordsDropped, static_cast<double>(dropped_seen_)});
    }
    if (hook_ != nullptr) {
      hook_(false);
    }
    if (!st_.stopping && tick + 1 >= cycles_) {
      s_.end_of_cycles_rt(st_, tick);  // the last cycle of the run: brake instead of just ending
    }
    if (st_.stopping && !stop_logged_) {
      stop_logged_ = true;
      (void)log_.try_push_rt(
          rt::LogRecord{tick, rt::LogEvent::kStopRequested, st_.last_speed_rad_s});
    }
    if (SimSession::stop_done_rt(st_, tick)) {
      (void)log_.try_push_rt(rt::LogRecord{tick, rt::LogEvent::kStopped, st_.last_speed_rad_s});
      return rt::CycleAction::kStop;
    }
    return rt::CycleAction::kContinue;
  }

 private:
  SimSession& s_;
  SimSession::PassState& st_;
  std::int64_t cycles_;
  rt::LogRing& log_;
  void (*hook_)(bool);
  PassTrace* trace_;
  bool stop_logged_ = false;
  bool epoch_set_ = false;
  std::uint64_t dropped_seen_ = 0;  // adaptation records dropped, as last logged
  const rt::Executive* executive_ = nullptr;
  const drivers::CycleSource* source_ = nullptr;
};

RunSummary SimSession::run_realtime(const RunOptions& options, const RealtimeOptions& rt_options,
                                    const std::atomic<bool>* stop) {
  if (!options.csv_file.empty()) {
    throw ConfigError("--csv: not available with --realtime (the loop does no file I/O)");
  }
  // Nothing may wait for the adaptation on the wall clock.
  const bool lockstep = lockstep_;
  lockstep_ = false;
  PassState st;
  begin_pass(st, options.recorder);
  const std::int64_t cycles = pass_cycles(options);
  rt::Telemetry telemetry;
  telemetry.start();
  rt::ExecutiveConfig ec = rt_options.executive;
  ec.period = setup_.period;
  if (cameras_ || trigger_) {
    // The software trigger fires on the loop's grid: fix slot 0 beforehand (the executive stays
    // on this grid even if its thread starts late) and start the camera on it.
    drivers::MonotonicClock mono;
    ec.start = mono.now() + std::chrono::milliseconds(300);
    if (cameras_) {
      cameras_->start(ec.start, setup_.period);
    }
    start_trigger(ec.start, true);
  }
  rt::MonotonicClock clock;
  rt::Executive executive(ec, clock);
  executive.set_cycle_source(rt_options.cycle_source);
  if (options.trace != nullptr) {
    options.trace->count = 0;
  }
  RealtimeBody body(*this, st, cycles, telemetry.log(), rt_options.cycle_hook, options.trace);
  body.set_executive(&executive);
  body.set_cycle_source(rt_options.cycle_source);
  rt::RtSetup setup;
  rt::ExecutiveResult result = rt::ExecutiveResult::kStopped;
  bool refused = false;
  const auto t_start = std::chrono::steady_clock::now();
  std::atomic<bool> loop_done{false};
  std::thread loop([&] {
    setup = rt::prepare_loop_thread(ec);
    if (rt_options.require_rt && !setup.realtime()) {
      refused = true;  // nothing started: the robot was never commanded
      loop_done.store(true, std::memory_order_release);
      return;
    }
    // The name operators see in `top -H` and perf; the allocation probe counts what the thread
    // does under it: from here (set-up done) until the executive returns.
    (void)pthread_setname_np(pthread_self(), "lt-loop");
    (void)telemetry.log().try_push_rt(rt::LogRecord{0, rt::LogEvent::kStarted, 0.0});
    result = executive.run(body, &telemetry.timing(), stop);
    (void)pthread_setname_np(pthread_self(), "lt-loop-done");
    loop_done.store(true, std::memory_order_release);
  });
  if (rt_options.service != nullptr) {
    (void)supervise_loop(
        *rt_options.service, [&executive] { return executive.progress(); }, loop_done, stop);
  }
  loop.join();
  if (rt_options.after_loop) {
    rt_options.after_loop();
  }
  if (thread_) {
    // The records the loop handed over last are still being consumed: the estimates after the
    // run (and the next pass's start) include them, and nothing reads the adaptation's state
    // while its thread still writes it.
    while (thread_->running() && thread_->consumed() < pushed_) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }
  if (cameras_) {
    cameras_->stop();
  }
  if (trigger_) {
    trigger_->stop();
  }
  release_recorder();
  lockstep_ = lockstep;
  const double wall =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  telemetry.stop();
  if (refused) {
    throw RtUnavailableError("--require-rt: no real-time scheduling for the loop thread: " +
                             setup.problems);
  }
  finish_pass(st, wall);
  RunSummary& s = st.summary;
  s.realtime = true;
  s.rt_ok = setup.realtime();
  s.preempt_rt = setup.preempt_rt;
  s.rt_problems = setup.problems;
  const rt::TimingSummary& ts = telemetry.summary();
  auto report = [](const rt::TimingHistogram& h) {
    return TimingReport{h.percentile_us(0.5), h.percentile_us(0.99), h.percentile_us(0.999),
                        static_cast<double>(h.max().count()) * 1e-3};
  };
  s.wakeup_latency = report(ts.wakeup_latency);
  s.compute = report(ts.compute);
  s.overruns = executive.stats().overruns;
  s.skipped_slots = executive.stats().skipped_slots;
  s.cycles_without_robot = executive.source_misses();
  s.timing_samples_dropped = ts.samples_dropped;
  if (result == rt::ExecutiveResult::kFault && !s.fault) {
    // The executive's bound ended the loop before the body saw the stop request.
    s.end = RunEnd::kOverrunFault;
    s.fault = true;
  }
  s.stopped_by_signal = s.end == RunEnd::kSignal;
  camera_summary(s, st);
  return s;
}

CalibrationResult SimSession::calibrate() {
  require_own_camera("calibrate");
  CalibrationResult result;
  result.truth = config_.sim.truth;
  cell_.restart(q0_);
  start_trigger(cell_.epoch(), false);
  cycle_.start_rt(read_start());
  cycle_.hold_rt(q0_);
  const double period_s = seconds(setup_.period);
  const auto settle = static_cast<std::int64_t>(std::ceil(config_.adapt.settle_s / period_s)) +
                      static_cast<std::int64_t>(config_.sim.latency_steps) +
                      static_cast<std::int64_t>(config_.sim.every_cycles) + 1;
  std::int64_t k = 0;
  rt::CycleRecord last_frame;
  bool have_frame = false;
  control::PoseHistory joints(static_cast<std::size_t>(
      2 * settle + std::llround(4.0 * config_.adapt.test_motion.duration_s / period_s) + 16));
  auto step = [&]() {
    const rt::CycleRecord rec = cycle_.step_rt(k, fixed_);
    if (rec.robot_status == drivers::DriverStatus::kOk) {
      joints.push_rt(rec.stamp, rec.q_measured);
    }
    cell_.advance_rt();
    ++k;
    return rec;
  };
  while (k < settle) {
    const rt::CycleRecord rec = step();
    if (rec.frame) {
      last_frame = rec;
      have_frame = true;
    }
  }
  if (!have_frame || last_frame.rows.count == 0 || !last_frame.rows.valid[0]) {
    throw TaskError(
        "test motion refused: the line is not visible in the middle image row at the "
        "start pose (no valid measurement in the last frame before the motion)");
  }
  // Along the camera's x axis (the image rows): the middle row's footprint on the plane is then
  // the same line in every image, so it sees the same line point whatever the line's angle.
  result.direction = cycle_.reference().camera_orientation().col(0);

  const control::TestMotion motion(config_.adapt.test_motion, result.direction);
  const std::int64_t k0 = k;
  cycle_.start_test_motion_rt(motion, k0);
  const std::int64_t end = k0 + motion.duration() / setup_.period + settle;
  std::vector<adapt::MiddleRowSample> samples;
  while (k < end) {
    const rt::CycleRecord rec = step();
    if (rec.frame && rec.rows.count > 0 && rec.rows.valid[0] && rec.frame_step >= k0) {
      samples.push_back({rec.trigger_stamp, rec.rows.xi[0], rec.rows.eta[0]});
    }
  }
  result.estimate =
      adapt::estimate_time_scale(samples, joints, cycle_.camera_module(), result.direction,
                                 setup_.period, fixed_, config_.adapt.time_scale);
  return result;
}

}  // namespace linetrack::firmware
