#include "trajectory_session.hpp"

#include <pthread.h>

#include <cmath>
#include <thread>

#include "linetrack/control/setpoint_limiter.hpp"
#include "linetrack/firmware/sim_session.hpp"
#include "linetrack/rt/cycle.hpp"
#include "linetrack/rt/executive.hpp"
#include "linetrack/rt/loop_clock.hpp"

namespace linetrack::firmware {
namespace {

control::JointVector to_vector(const drivers::JointArray& a) {
  control::JointVector q;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    q[static_cast<Eigen::Index>(j)] = a[j];
  }
  return q;
}

class TrajectoryBody final : public rt::CycleBody {
 public:
  TrajectoryBody(const AppConfig& c, drivers::RobotInterface& robot,
                 const control::JointVector& start, std::vector<TrajectorySegment>& segments,
                 std::atomic<std::size_t>& done, TrajectoryStats& stats)
      : robot_(robot),
        // The loop's margin too: the robot's view of our setpoints (its reported setpoint,
        // rounded) is a little off ours, and the margin keeps that inside its limits.
        limiter_(rt::commanded_limits(c.cycle.limits, c.cycle.limit_margin),
                 static_cast<double>(c.cycle.period.count()) * 1e-9),
        period_s_(static_cast<double>(c.cycle.period.count()) * 1e-9),
        segments_(segments),
        done_(done),
        stats_(stats),
        hold_(start),
        last_(start) {
    limiter_.reset_rt(start);
  }

  rt::CycleAction cycle_rt(std::int64_t /*tick*/, rt::StopRequest stop) noexcept override {
    ++stats_.cycles;
    drivers::JointSample s;
    const drivers::DriverStatus status = robot_.read_joints_rt(s);
    const bool sample = status == drivers::DriverStatus::kOk;
    bool disturbed = !sample;
    stats_.missing_samples += sample ? 0 : 1;
    if (sample && s.drives_moved_on) {
      // The robot held or moved on without our setpoint: continue from its own state.
      limiter_.resume_rt(to_vector(s.demand_position), to_vector(s.demand_velocity));
      ++stats_.robot_moved_on;
      disturbed = true;
    }
    if (!stopping_) {
      if (status == drivers::DriverStatus::kFault) {
        begin_stop(RunEnd::kRobotFault);
      } else if (stop == rt::StopRequest::kSignal) {
        begin_stop(RunEnd::kSignal);
      } else if (stop == rt::StopRequest::kOverrunFault) {
        begin_stop(RunEnd::kOverrunFault);
      }
    }
    control::JointVector target = hold_;
    TrajectorySegment* recording = nullptr;
    std::size_t index = 0;
    if (!stopping_) {
      TrajectorySegment& seg = segments_[segment_];
      if (seg.gate != nullptr && !seg.gate->load(std::memory_order_acquire)) {
        ++stats_.gate_wait_cycles;  // hold where the last segment ended (its targets not ready)
      } else {
        target = seg.target[index_];
        if (seg.record) {
          recording = &seg;
          index = index_;
          seg.measured[index] = sample ? to_vector(s.position) : last_;
          seg.usable[index] = disturbed ? 0 : 1;
        }
        if (++index_ == seg.target.size()) {
          hold_ = seg.target.back();
          index_ = 0;
          ++segment_;
          done_.store(static_cast<std::size_t>(segment_), std::memory_order_release);
          if (segment_ == segments_.size()) {
            begin_stop(RunEnd::kCompleted);
          }
        }
      }
    }
    control::LimitReport report;
    const control::JointVector cmd = limiter_.apply_rt(target, report);
    stats_.limited += report.any() ? 1 : 0;
    if (recording != nullptr) {
      recording->sent[index] = cmd;  // the limiter's output is what the arm was commanded
    }
    drivers::JointSetpoint sp;
    for (std::size_t j = 0; j < control::kJoints; ++j) {
      sp.position[j] = cmd[static_cast<Eigen::Index>(j)];
    }
    (void)robot_.send_setpoint_rt(sp);
    // At rest: no joint moved by more than a micro-radian per second's worth this cycle.
    const bool rest = ((cmd - last_).cwiseAbs().array() <= 1e-6 * period_s_).all();
    last_ = cmd;
    if (stopping_ && rest) {
      stats_.at_rest = true;
      return rt::CycleAction::kStop;
    }
    return rt::CycleAction::kContinue;
  }

 private:
  void begin_stop(RunEnd end) noexcept {
    stopping_ = true;
    stats_.end = end;
    if (end != RunEnd::kCompleted) {
      hold_ = limiter_.last();  // brake where it is: the limiter decelerates within the limits
    }
  }

  drivers::RobotInterface& robot_;
  control::SetpointLimiter limiter_;
  double period_s_;
  std::vector<TrajectorySegment>& segments_;
  std::atomic<std::size_t>& done_;
  TrajectoryStats& stats_;
  control::JointVector hold_;
  control::JointVector last_;
  std::size_t segment_ = 0;
  std::size_t index_ = 0;
  bool stopping_ = false;
};

}  // namespace

control::JointVector read_robot_joints(drivers::RobotInterface& robot) {
  drivers::JointSample s;
  // A few tries: one late reply (a drive, the bus, a stalled emulator) is no reason to give up
  // before anything moved; a robot that never answers still is.
  drivers::DriverStatus status = robot.read_joints_rt(s);
  for (int attempt = 1; attempt < 5 && status == drivers::DriverStatus::kNoData; ++attempt) {
    status = robot.read_joints_rt(s);
  }
  if (status != drivers::DriverStatus::kOk) {
    throw TaskError("robot interface gave no joint sample at start-up");
  }
  // A robot that reports the setpoint it holds starts the next loop there: after a loop that
  // just ended, the actual joints still trail it by the servo's lag, and a first setpoint at
  // them would be a one-cycle jump (seen through RSI after the test motion: 0.3 mrad, 20 rad/s^2
  // on a 4 ms cycle).
  return to_vector(s.has_demand ? s.demand_position : s.position);
}

TrajectoryStats run_trajectory_session(const AppConfig& config, RobotLink& link,
                                       const control::JointVector& start,
                                       std::vector<TrajectorySegment>& segments,
                                       std::atomic<std::size_t>& segments_done,
                                       const std::atomic<bool>* stop,
                                       const std::function<void()>& after_loop) {
  if (link.robot() == nullptr || segments.empty()) {
    throw TaskError("a trajectory session needs an external robot and a trajectory");
  }
  for (TrajectorySegment& seg : segments) {
    if (seg.target.empty()) {
      throw TaskError("a trajectory segment without targets");
    }
    if (seg.record) {
      seg.sent.assign(seg.target.size(), start);
      seg.measured.assign(seg.target.size(), start);
      seg.usable.assign(seg.target.size(), 0);
    }
  }
  TrajectoryStats stats;
  TrajectoryBody body(config, *link.robot(), start, segments, segments_done, stats);
  rt::ExecutiveConfig ec = config.executive;
  ec.period = config.cycle.period;
  rt::MonotonicClock clock;
  rt::Executive executive(ec, clock);
  executive.set_cycle_source(link.cycle_source());
  rt::RtSetup setup;
  std::thread loop([&] {
    setup = rt::prepare_loop_thread(ec);
    (void)pthread_setname_np(pthread_self(), "lt-loop");
    const rt::ExecutiveResult r = executive.run(body, nullptr, stop);
    (void)pthread_setname_np(pthread_self(), "lt-loop-done");  // the allocation probe's end
    if (r == rt::ExecutiveResult::kFault && stats.end == RunEnd::kCompleted && !stats.at_rest) {
      stats.end = RunEnd::kOverrunFault;
    }
  });
  loop.join();
  if (after_loop) {
    after_loop();
  }
  stats.overruns = executive.stats().overruns;
  stats.rt_ok = setup.realtime();
  stats.rt_problems = setup.problems;
  return stats;
}

}  // namespace linetrack::firmware
