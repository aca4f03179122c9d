#pragma once
/// @file
/// A robot controller behind KUKA RSI, for tests and for users without a robot: the peer of
/// RsiRobot. It owns the simulated arm and its vendor servo (the cell's joint dynamics: dead
/// time, second-order lag), sends `<Rob>` every cycle from its own clock (IPOC in ms, an
/// optional drift), takes the reply to each packet until its next cycle, applies the
/// corrections by the RSI_ON mode and each element's HOLDON rule, keeps the Delay count of late
/// replies and stops RSI after its Timeout count of them. It reads the same ethernet file.
///
/// Loopback only: the constructor refuses any sensor address outside 127.0.0.0/8.
///
/// Late replies: a reply echoing packet n's IPOC counts only if it arrives before the cycle
/// after n starts; otherwise that cycle runs with the HOLDON rule (1: the last correction
/// stays; 0: it is reset to zero) and Delay is incremented. Whether the controller's Timeout
/// counts late replies in a row or in total is not documented: `timeout_rule` chooses.
/// The count starts with the first reply (RSI_ON is issued once the sensor answers).
///
/// The check: every cycle the controller's setpoint (start + correction) is compared with the
/// joint limits: velocity and acceleration from its own setpoint history, separately for
/// cycles that followed a reply (the sensor's setpoints) and for those the HOLDON rule made
/// (the controller's reaction). Not RT (a simulator).

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "linetrack/drivers/robot_interface.hpp"
#include "linetrack/drivers/rsi/ethernet_config.hpp"
#include "linetrack/drivers/rsi/rsi_robot.hpp"
#include "linetrack/drivers/sim/arm_dynamics.hpp"

namespace linetrack::drivers::rsi {

enum class TimeoutRule : std::uint8_t { kCumulative, kConsecutive };

struct ControllerFaults {
  std::int64_t drop_from = -1;  ///< packets n >= drop_from are not sent ...
  std::int64_t drop_count = 0;  ///< ... this many (-1: for good)
  std::int64_t delay_at = -1;   ///< packet n leaves delay late
  std::chrono::nanoseconds delay{0};
  std::int64_t duplicate_at = -1;  ///< packet n is sent twice
  std::int64_t reorder_at = -1;    ///< packets n and n + 1 leave in swapped order
  std::int64_t garbage_at = -1;    ///< a malformed datagram before packet n
  std::int64_t oversize_at = -1;   ///< an oversize datagram before packet n
  std::int64_t stall_at = -1;      ///< the controller stalls at cycle n for stall ...
  std::chrono::nanoseconds stall{0};
  /// A reply counts only if it comes this soon after its packet left (0: until the next
  /// cycle): a small one makes every reply late (the controller's Timeout, on purpose).
  std::chrono::nanoseconds reply_window{0};
};

struct ControllerSimConfig {
  EthernetConfig ethernet;
  std::string sensor_address = "127.0.0.1";  ///< where the packets go (port: the file's)
  CorrectionMode mode = CorrectionMode::kAbsolute;
  std::chrono::nanoseconds cycle{4'000'000};
  double drift_ppm = 0.0;  ///< the controller's clock against CLOCK_MONOTONIC
  std::int64_t ipoc_start = 3'600'000;
  std::array<sim::JointDynamicsConfig, kJoints> dynamics{};  ///< the linear arm's
  sim::ArmModel arm_model = sim::ArmModel::kLinear;
  sim::MujocoArmConfig mujoco;  ///< the rigid-body arm's (arm_model kMujoco)
  std::size_t substeps = 8;
  std::array<double, kJoints> initial_rad{};
  std::array<double, kJoints> axis_sign{1, 1, 1, 1, 1, 1};
  std::array<double, kJoints> axis_offset_deg{};
  std::array<double, kJoints> velocity_max{};      ///< rad/s (0: not checked)
  std::array<double, kJoints> acceleration_max{};  ///< rad/s^2
  int timeout = 100;  ///< late replies until RSI stops (the ETHERNET object's Timeout)
  TimeoutRule timeout_rule = TimeoutRule::kCumulative;
  std::string correction_element = "AK";
  std::string stop_tag = "Stop";
  ControllerFaults faults;
};

struct ControllerSimStats {
  std::int64_t cycles = 0;
  std::int64_t packets_sent = 0;
  std::int64_t replies = 0;              ///< taken in time
  std::int64_t late = 0;                 ///< cycles without a reply in time (Delay)
  std::int64_t stale_replies = 0;        ///< echoing an older IPOC than the newest packet sent
  std::int64_t bad_replies = 0;          ///< not parseable, wrong Type, wrong tags
  std::int64_t setpoint_violations = 0;  ///< of the sensor's corrections, as followed
  std::int64_t reaction_violations = 0;  ///< of HOLDON cycles
  std::int64_t holdon_cycles = 0;
  bool stopped_by_timeout = false;
  bool stopped_by_sensor = false;  ///< the stop flag came
  std::int64_t stop_cycle = -1;
  std::vector<std::string> violation_log;  ///< the first few, described
  std::string last_bad_reply;
};

class ControllerSim {
 public:
  /// Throws RsiError: a sensor address outside loopback, a correction element the file lacks.
  explicit ControllerSim(const ControllerSimConfig& config);
  ~ControllerSim();
  ControllerSim(const ControllerSim&) = delete;
  ControllerSim& operator=(const ControllerSim&) = delete;

  /// Runs until @p stop, RSI stopped (timeout, the stop flag) or @p max_cycles (-1: none).
  void run(const std::atomic<bool>& stop, std::int64_t max_cycles = -1);

  [[nodiscard]] const ControllerSimStats& stats() const noexcept { return stats_; }
  /// The arm's joint positions (rad), as its servo has them now.
  [[nodiscard]] JointArray position() const;
  /// The controller's setpoint (rad) now.
  [[nodiscard]] JointArray setpoint() const;
  /// One line for scripts and tests.
  [[nodiscard]] std::string report() const;

 private:
  struct Reply;
  void send_packet(std::int64_t n, bool allow_faults);
  void send_raw(const std::string& bytes);
  bool parse_reply(const char* data, std::size_t size, Reply& out);
  void check_setpoint(const std::array<double, kJoints>& s, bool reaction);

  ControllerSimConfig config_;
  int fd_ = -1;
  std::int64_t cycle_ms_ = 4;
  std::unique_ptr<sim::ArmDynamics> arm_;
  std::array<double, kJoints> start_deg_{};
  std::array<double, kJoints> correction_{};  // deg, as the controller holds it
  std::array<double, kJoints> setpoint_deg_{};
  std::array<std::array<double, kJoints>, 2> history_{};  // setpoints of the last two cycles
  int history_n_ = 0;
  std::int64_t consecutive_late_ = 0;
  bool answered_once_ = false;
  std::string held_packet_;  // reorder: the packet held back
  std::int64_t delay_count_ = 0;
  ControllerSimStats stats_;
};

}  // namespace linetrack::drivers::rsi
