#pragma once
/// @file
/// Six CiA 402 drives on a CAN bus, the peer of the master in tests and of `linetrack-drivesim`:
/// SDO server (expedited) over the object dictionary entries the master configures, NMT with
/// boot-up, heartbeat producer, the CiA 402 state machine, TPDO1 on SYNC (statusword + position
/// actual), RPDO1 (controlword + target) latched at the next SYNC as CiA 301 prescribes for
/// synchronous PDOs, and per joint the simulated cell's joint dynamics (the drive's own dead time
/// is one cycle less than the cell's: the SYNC latching is the other). TPDO2 on SYNC: position
/// and velocity demand (0x6062, 0x606B) of the period. Quick stop brakes on a ramp (0x6085,
/// 0x605A = 6), a fault too (0x605E = 2). A period without a fresh setpoint (no SYNC: the
/// drive's own timer; or no RPDO since the last period) runs the missing-setpoint reaction:
/// extrapolation with the last velocity for 0x2070 periods, then braking on 0x6085 to rest, the
/// drive staying in "operation enabled" (statusword bit 12 clear while it does not follow).
/// The synchronous window (0x1007, CiA 301): a SYNC the simulator handles after its window
/// (the simulator's process was late: an emulator stall) is run but not answered, and an RPDO
/// whose kernel stamp is past the window of the last SYNC is discarded, so neither a report nor
/// a setpoint is ever taken for a later period than its own.
/// Fault injection per node: drop TPDOs, send an EMCY, go to fault, stop the heartbeat. Not RT
/// (a simulator).

#include <array>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "linetrack/drivers/can/can_bus.hpp"
#include "linetrack/drivers/canopen/canopen.hpp"
#include "linetrack/drivers/robot_interface.hpp"
#include "linetrack/drivers/sim/arm_dynamics.hpp"

namespace linetrack::drivers::canopen {

struct DriveSimConfig {
  std::array<std::uint8_t, kJoints> node_ids{1, 2, 3, 4, 5, 6};
  std::array<double, kJoints> counts_per_rev{};
  std::array<double, kJoints> gear_ratio{};
  std::array<sim::JointDynamicsConfig, kJoints> dynamics{};  ///< the cell's (dead time incl.)
  /// The arm behind the six drives: one body (kMujoco: its joints coupled) stepped once per
  /// period after every node took its setpoint.
  sim::ArmModel arm_model = sim::ArmModel::kLinear;
  sim::MujocoArmConfig mujoco;
  std::size_t substeps = 8;
  std::array<double, kJoints> initial_rad{};
  double quick_stop_decel_rad_s2 = 8.0;  ///< 0x6085 until the master writes it
  /// Joint limits the drive checks the setpoint of every period against (0: not checked).
  std::array<double, kJoints> velocity_max{};
  std::array<double, kJoints> acceleration_max{};
};

struct DriveFaults {
  std::uint64_t drop_tpdo_from_sync = ~0ULL;  ///< drop TPDOs of SYNC n, n+1, ...
  std::uint64_t drop_tpdo_count = 0;
  std::uint64_t emcy_at_sync = ~0ULL;  ///< send EMCY (and enter fault) at SYNC n
  std::uint16_t emcy_code = 0x2310;
  std::uint64_t fault_at_sync = ~0ULL;  ///< enter fault silently at SYNC n
  std::uint64_t heartbeat_off_from_sync = ~0ULL;
  bool reject_mode = false;  ///< abort the write of 0x6060 (invalid value for parameter)
};

class DriveSimulator {
 public:
  /// @p clock: when the simulator handles a frame (the synchronous window is judged against
  /// it); null: at the frame's own stamp (never late).
  DriveSimulator(can::CanBus& bus, const DriveSimConfig& config, const can::Clock* clock = nullptr);
  ~DriveSimulator();

  /// Processes one frame from the bus (replies go out on the bus).
  void handle(const can::CanFrame& f);
  /// Sends the heartbeats that are due at @p now, and runs the drives' own SYNC watch: once no
  /// SYNC came for kSyncWatchPeriods periods (at least kSyncWatchMin), the master is taken to be
  /// gone and every period since the last SYNC runs on the drives' own timer as it falls due
  /// (the missing-setpoint reaction: extrapolate, then brake to rest), not only when a SYNC
  /// comes again. A SYNC merely late (an emulator stall) is still caught up on its arrival.
  void poll(std::chrono::nanoseconds now);
  static constexpr std::int64_t kSyncWatchPeriods = 10;
  static constexpr std::chrono::nanoseconds kSyncWatchMin{250'000'000};
  /// Periods the SYNC watch ran (the master silent).
  [[nodiscard]] std::uint64_t watched_periods() const noexcept { return watched_periods_; }

  DriveFaults& faults(std::size_t joint) { return faults_.at(joint); }
  [[nodiscard]] DriveState state(std::size_t joint) const;
  [[nodiscard]] NmtState nmt(std::size_t joint) const;
  [[nodiscard]] double position_rad(std::size_t joint) const;
  [[nodiscard]] double velocity_rad_s(std::size_t joint) const;
  [[nodiscard]] std::uint64_t syncs() const noexcept { return syncs_; }
  /// Periods that passed without a SYNC (late SYNCs): the drives ran them on their own timer.
  [[nodiscard]] std::uint64_t held_periods() const noexcept { return held_periods_; }
  /// Drive periods (over all drives) without a fresh setpoint: the missing-setpoint reaction,
  /// of which extrapolated, and braking (not yet at rest).
  [[nodiscard]] std::uint64_t missing_setpoints() const noexcept { return missing_setpoints_; }
  [[nodiscard]] std::uint64_t extrapolated() const noexcept { return extrapolated_; }
  [[nodiscard]] std::uint64_t braked() const noexcept { return braked_; }
  /// Periods in which a setpoint from the master, as the drive followed it, broke the joint's
  /// velocity or acceleration limit from the drive's own setpoint state, over all drives: what
  /// the drives saw (a jump after a reaction counts), not the master's intent.
  [[nodiscard]] std::uint64_t setpoint_violations() const noexcept { return violations_; }
  /// The same for the drives' own reactions (missing setpoint, quick stop, fault): zero unless
  /// a reaction is defined outside the limits (e.g. 0x6085 above a joint's acceleration).
  [[nodiscard]] std::uint64_t reaction_violations() const noexcept { return reaction_violations_; }
  /// SYNCs handled after their synchronous window, over all drives: their TPDOs not sent.
  [[nodiscard]] std::uint64_t tpdo_window_expired() const noexcept { return tpdo_window_expired_; }
  /// TPDOs that still went out after the window: the simulator was preempted between its check
  /// and the send (microseconds; an emulator stall landing there). Reported, not prevented.
  [[nodiscard]] std::uint64_t tpdo_sent_late() const noexcept { return tpdo_sent_late_; }
  /// RPDOs received after the window of the last SYNC, over all drives: discarded.
  [[nodiscard]] std::uint64_t rpdo_discarded() const noexcept { return rpdo_discarded_; }
  /// The first few violations, described (node, SYNC, velocity, acceleration), for the report.
  [[nodiscard]] const std::vector<std::string>& violation_log() const noexcept {
    return violation_log_;
  }
  /// SDO requests served, in order (index << 8 | sub), per node: the configuration sequence.
  [[nodiscard]] const std::vector<std::uint32_t>& sdo_log(std::size_t joint) const;

 private:
  struct Node;
  void on_sync(std::chrono::nanoseconds stamp);
  void advance_held(std::chrono::nanoseconds start);
  double period_setpoint(Node& n, std::chrono::nanoseconds start);
  void follow(std::size_t joint, double setpoint, bool from_master);
  /// The node's interpolation period from 0x60C2; the arm is rebuilt (at its pose, at rest)
  /// when it changes.
  void adopt_period(Node& n);
  /// One period of the arm with every joint's staged setpoint (after all nodes took theirs).
  void step_arm();
  /// 0x1007 of the first node (the master writes the same on all), 0: no window.
  [[nodiscard]] std::chrono::nanoseconds sync_window() const;
  can::CanBus& bus_;
  DriveSimConfig config_;
  const can::Clock* clock_;
  std::vector<std::unique_ptr<Node>> nodes_;
  std::unique_ptr<sim::ArmDynamics> arm_;
  double arm_period_ = 0.02;
  control::JointVector staged_ = control::JointVector::Zero();
  std::array<DriveFaults, kJoints> faults_{};
  std::uint64_t syncs_ = 0;
  std::uint64_t held_periods_ = 0;
  std::uint64_t violations_ = 0;
  std::uint64_t reaction_violations_ = 0;
  std::uint64_t missing_setpoints_ = 0;
  std::uint64_t extrapolated_ = 0;
  std::uint64_t braked_ = 0;
  std::uint64_t tpdo_window_expired_ = 0;
  std::uint64_t tpdo_sent_late_ = 0;
  std::uint64_t rpdo_discarded_ = 0;
  std::vector<std::string> violation_log_;
  std::chrono::nanoseconds last_sync_{0};  // receive stamp of the last SYNC
  std::int64_t own_periods_ = 0;           // periods since last_sync_ already run by the SYNC watch
  std::uint64_t watched_periods_ = 0;
};

}  // namespace linetrack::drivers::canopen
