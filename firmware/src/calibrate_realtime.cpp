// `calibrate` through an external robot (robot.interface canopen or rsi): the test motion of
// paper sec. 2.1 on the RT executive, the cell's camera rendering from the joints the robot
// reports. Same phases as SimSession::calibrate() on the virtual clock: hold at the start pose
// until the line is seen, the test motion, hold until it settled; then a controlled stop.
#include <pthread.h>

#include <cmath>
#include <optional>
#include <thread>

#include "linetrack/adapt/time_scale_estimator.hpp"
#include "linetrack/control/pose_history.hpp"
#include "linetrack/control/test_motion.hpp"
#include "linetrack/drivers/clock.hpp"
#include "linetrack/drivers/trigger/trigger.hpp"
#include "linetrack/firmware/sim_session.hpp"
#include "linetrack/rt/executive.hpp"
#include "linetrack/rt/loop_clock.hpp"

namespace linetrack::firmware {
namespace {
double seconds(std::chrono::nanoseconds t) { return static_cast<double>(t.count()) * 1e-9; }
}  // namespace

class CalibrateBody final : public rt::CycleBody {
 public:
  CalibrateBody(SimSession& s, SimSession::PassState& st, const rt::Executive& executive,
                std::int64_t settle, control::PoseHistory& joints,
                std::vector<adapt::MiddleRowSample>& samples)
      : s_(s),
        st_(st),
        executive_(executive),
        settle_(settle),
        joints_(joints),
        samples_(samples) {}

  /// The robot that clocks the loop (RSI), if any: the trigger follows its grid.
  void set_cycle_source(const drivers::CycleSource* source) noexcept { source_ = source; }

  rt::CycleAction cycle_rt(std::int64_t tick, rt::StopRequest stop) noexcept override {
    if (source_ != nullptr && s_.trigger_) {
      s_.trigger_->follow_rt(source_->cycle_grid());  // the pulses in phase with the robot
    }
    if (!epoch_set_) {
      // The robot stamps on CLOCK_MONOTONIC: the cell and the cycle's grid start at slot 0.
      const std::chrono::nanoseconds epoch = executive_.start();
      s_.cell_.set_epoch(epoch);
      s_.set_trigger_slot_base_rt(source_ != nullptr, epoch);
      s_.cycle_.start_rt(s_.start_q_, epoch);
      s_.cycle_.hold_rt(s_.start_q_);
      epoch_set_ = true;
    }
    s_.skip_to_rt(tick, executive_.source_event_missing());
    if (stop != rt::StopRequest::kNone) {
      s_.begin_stop_rt(
          st_, tick,
          stop == rt::StopRequest::kOverrunFault ? RunEnd::kOverrunFault : RunEnd::kSignal);
    }
    const rt::CycleRecord rec = s_.step_once(tick, st_);
    if (rec.robot_status == drivers::DriverStatus::kOk) {
      joints_.push_rt(rec.stamp, rec.q_measured);
    }
    if (!st_.stopping) {
      phase_rt(tick, rec);
    }
    if (SimSession::stop_done_rt(st_, tick)) {
      return rt::CycleAction::kStop;
    }
    return rt::CycleAction::kContinue;
  }

  [[nodiscard]] bool refused() const noexcept { return refused_; }
  [[nodiscard]] bool completed() const noexcept { return completed_; }
  [[nodiscard]] const control::Vec3& direction() const noexcept { return direction_; }

 private:
  void phase_rt(std::int64_t tick, const rt::CycleRecord& rec) noexcept {
    const std::int64_t k = tick - (first_tick_ < 0 ? (first_tick_ = tick) : first_tick_);
    if (motion_start_ < 0) {
      if (rec.frame) {
        seen_ = rec.rows.count > 0 && rec.rows.valid[0];
      }
      if (k < settle_) {
        return;
      }
      if (!seen_) {
        refused_ = true;  // the line is not in the middle row at the start pose
        s_.begin_stop_rt(st_, tick, RunEnd::kCompleted);
        return;
      }
      // Along the camera's x axis (the image rows), as on the virtual clock.
      direction_ = s_.cycle_.reference().camera_orientation().col(0);
      motion_.emplace(s_.config_.adapt.test_motion, direction_);
      motion_start_ = rec.step + 1;
      s_.cycle_.start_test_motion_rt(*motion_, motion_start_);
      motion_end_ = tick + motion_->duration() / s_.setup_.period + settle_;
      return;
    }
    if (rec.frame && rec.rows.count > 0 && rec.rows.valid[0] && rec.frame_step >= motion_start_ &&
        samples_.size() < samples_.capacity()) {
      samples_.push_back({rec.trigger_stamp, rec.rows.xi[0], rec.rows.eta[0]});  // reserved
    }
    if (tick >= motion_end_) {
      completed_ = true;
      s_.begin_stop_rt(st_, tick, RunEnd::kCompleted);
    }
  }

  SimSession& s_;
  SimSession::PassState& st_;
  const rt::Executive& executive_;
  std::int64_t settle_;
  control::PoseHistory& joints_;
  std::vector<adapt::MiddleRowSample>& samples_;
  std::optional<control::TestMotion> motion_;
  control::Vec3 direction_ = control::Vec3::Zero();
  std::int64_t first_tick_ = -1;
  std::int64_t motion_start_ = -1;
  std::int64_t motion_end_ = 0;
  bool epoch_set_ = false;
  const drivers::CycleSource* source_ = nullptr;
  bool seen_ = false;
  bool refused_ = false;
  bool completed_ = false;
};

CalibrationResult SimSession::calibrate_realtime(const RealtimeOptions& rt_options,
                                                 const std::atomic<bool>* stop) {
  require_own_camera("calibrate");
  if (external_robot_ == nullptr) {
    throw TaskError("calibrate on the wall clock needs an external robot (robot.interface)");
  }
  const bool lockstep = lockstep_;
  lockstep_ = false;
  CalibrationResult result;
  result.truth = config_.sim.truth;
  PassState st;
  begin_pass(st, nullptr);
  const double period_s = seconds(setup_.period);
  const auto settle = static_cast<std::int64_t>(std::ceil(config_.adapt.settle_s / period_s)) +
                      static_cast<std::int64_t>(config_.sim.latency_steps) +
                      static_cast<std::int64_t>(config_.sim.every_cycles) + 1;
  const auto motion_cycles = static_cast<std::int64_t>(
      std::llround(4.0 * config_.adapt.test_motion.duration_s / period_s));
  control::PoseHistory joints(static_cast<std::size_t>(2 * settle + motion_cycles + 16));
  std::vector<adapt::MiddleRowSample> samples;
  samples.reserve(static_cast<std::size_t>(motion_cycles + settle + 16));
  rt::ExecutiveConfig ec = rt_options.executive;
  ec.period = setup_.period;
  if (trigger_) {
    // On the wall clock (the loop's own grid; with a robot as the clock master the pulses
    // follow its grid from the first cycle on).
    drivers::MonotonicClock mono;
    ec.start = mono.now() + std::chrono::milliseconds(300);
    start_trigger(ec.start, true);
  }
  rt::MonotonicClock clock;
  rt::Executive executive(ec, clock);
  executive.set_cycle_source(rt_options.cycle_source);
  CalibrateBody body(*this, st, executive, settle, joints, samples);
  body.set_cycle_source(rt_options.cycle_source);
  rt::ExecutiveResult r = rt::ExecutiveResult::kStopped;
  std::thread loop([&] {
    (void)rt::prepare_loop_thread(ec);
    (void)pthread_setname_np(pthread_self(), "lt-loop");
    r = executive.run(body, nullptr, stop);
    (void)pthread_setname_np(pthread_self(), "lt-loop-done");  // the allocation probe's end
  });
  loop.join();
  if (rt_options.after_loop) {
    rt_options.after_loop();
  }
  if (trigger_) {
    trigger_->stop();
  }
  lockstep_ = lockstep;
  finish_pass(st, 0.0);
  const RunSummary& s = st.summary;
  if (body.refused()) {
    throw TaskError(
        "test motion refused: the line is not visible in the middle image row at the "
        "start pose (no valid measurement in the last frame before the motion)");
  }
  if (!body.completed() || is_fault(s.end) || r == rt::ExecutiveResult::kFault) {
    throw TaskError(std::string("calibrate: the test motion ended early (") + to_string(s.end) +
                    "); the arm was brought to rest" + (s.end_at_rest ? "" : " (not confirmed)") +
                    "; nothing written");
  }
  result.direction = body.direction();
  result.estimate =
      adapt::estimate_time_scale(samples, joints, cycle_.camera_module(), result.direction,
                                 setup_.period, fixed_, config_.adapt.time_scale);
  result.external = true;
  result.cycles = static_cast<std::int64_t>(s.cycles);
  result.limit_violations = s.sim.velocity_limit_violations + s.sim.acceleration_limit_violations +
                            s.sim.position_limit_violations;
  return result;
}

}  // namespace linetrack::firmware
