#pragma once
// Joint trajectories driven through an external robot (robot.interface canopen or rsi) on the
// RT executive, in one continuous session: the excitation and validation runs of `identify`.
// Every target passes the setpoint limiter (a trajectory that starts or ends with a velocity
// step, or a controller that held, never makes a setpoint jump); a run that ends early (a
// signal, a robot fault, an overrun fault) brakes to rest within the limits.
#include <atomic>
#include <cstdint>
#include <functional>
#include <vector>

#include "linetrack/control/types.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/sim_job.hpp"
#include "robot_link.hpp"

namespace linetrack::firmware {

/// Targets sent one per cycle. A gated segment holds its first target until its gate opens
/// (another thread writes its targets meanwhile and opens it with release order).
struct TrajectorySegment {
  std::vector<control::JointVector> target;
  bool record = false;
  const std::atomic<bool>* gate = nullptr;
  // Filled when recorded, one per target:
  std::vector<control::JointVector> sent;      ///< what the limiter let through (rad)
  std::vector<control::JointVector> measured;  ///< the joints read in that cycle, before sending
  /// 0: no sample that cycle, or the robot held or moved on without the setpoint (its state no
  /// longer follows what was sent); 1: a clean pair.
  std::vector<std::uint8_t> usable;
};

struct TrajectoryStats {
  RunEnd end = RunEnd::kCompleted;  ///< completed, signal, robot_fault or overrun_fault
  std::int64_t cycles = 0;
  std::int64_t missing_samples = 0;  ///< cycles without a joint sample
  std::int64_t robot_moved_on = 0;   ///< the robot held or moved on: the limiter resumed there
  std::int64_t limited = 0;          ///< cycles the limiter changed the target
  std::int64_t gate_wait_cycles = 0;
  bool at_rest = false;
  std::uint64_t overruns = 0;
  bool rt_ok = false;
  std::string rt_problems;
};

/// Where the next loop starts (a few tries): the setpoint the robot holds where it reports one
/// (JointSample::has_demand), else its measured joints. Throws TaskError.
control::JointVector read_robot_joints(drivers::RobotInterface& robot);

/// Runs @p segments through @p link's robot from @p start (where it stands); blocks until the
/// arm is at rest. @p segments_done counts the segments finished (release order), for the thread
/// that fills a gated segment. The vectors are allocated before the loop starts. @p after_loop
/// (optional) is called as soon as the loop's thread ended (e.g. to park the link). Not RT.
TrajectoryStats run_trajectory_session(const AppConfig& config, RobotLink& link,
                                       const control::JointVector& start,
                                       std::vector<TrajectorySegment>& segments,
                                       std::atomic<std::size_t>& segments_done,
                                       const std::atomic<bool>* stop,
                                       const std::function<void()>& after_loop = {});

}  // namespace linetrack::firmware
