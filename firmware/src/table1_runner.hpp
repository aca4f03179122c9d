#pragma once
// Where the passes of `experiment table1` run: on the simulated cell's virtual clock, or through
// an external robot (robot.interface rsi) in real time, clocked by it. Through the robot the
// cell's camera renders from the joints the robot reports, so the simulated cable stays the
// truth. The arm goes back to where it stood at the start before every pass (a joint move within
// half the limits, through the setpoint limiter), and between two loops the link is parked (RSI
// answers every packet with a hold), so the controller never counts a late reply meanwhile.
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "linetrack/firmware/experiment.hpp"
#include "linetrack/firmware/sim_session.hpp"
#include "robot_link.hpp"

namespace linetrack::firmware {

class Table1Runner {
 public:
  /// @p link null, or without an external robot: the virtual clock. @p stop: a signal.
  Table1Runner(const AppConfig& config, RobotLink* link, const std::atomic<bool>* stop);

  [[nodiscard]] bool external() const noexcept { return robot_ != nullptr; }
  /// A session for one row, with the adaptation thread when @p online.
  [[nodiscard]] std::unique_ptr<SimSession> session(const control::CalibrationParams& initial,
                                                    bool online) const;
  /// The test motion (paper sec. 2.1). Throws TaskError.
  CalibrationResult calibrate();
  /// One pass along the path; @p csv_file (empty: none) gets the figure's cycles. Throws
  /// TaskError when a pass through the robot ends other than by its path or its duration.
  RunSummary pass(SimSession& session, const std::string& csv_file);
  /// What ran through the robot, into @p t.
  void report(Table1& t) const;

 private:
  void move_back();
  /// For RealtimeOptions::after_loop: parks the link as soon as a loop's thread ended.
  std::function<void()> park_at_once();
  /// Throws TaskError when that park failed (the robot's session ended).
  void require_parked(const std::string& after) const;

  const AppConfig& config_;
  RobotLink* link_;
  drivers::RobotInterface* robot_ = nullptr;
  const std::atomic<bool>* stop_;
  control::JointVector home_ = control::JointVector::Zero();
  std::size_t passes_ = 0;
  std::size_t moves_back_ = 0;
  std::int64_t cycles_ = 0;
  std::uint64_t violations_ = 0;
  std::uint64_t limited_ = 0;
  bool parked_ = false;
};

}  // namespace linetrack::firmware
