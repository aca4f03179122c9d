#pragma once
/// @file
/// The robot interface over CANopen: a master for the six CiA 402 joint drives in cyclic
/// synchronous position mode (CSP).
///
/// Start-up (start(), not RT): NMT reset communication, boot-up of every node, expedited SDOs to
/// configure each node (heartbeat producer 0x1017, mode 0x6060 = 8, interpolation period 0x60C2
/// from the loop period, RPDO1 = controlword 0x6040 + target 0x607A, TPDO1 on SYNC = statusword
/// 0x6041 + position actual 0x6064, TPDO2 on SYNC = position demand 0x6062 + velocity demand
/// 0x606B, the reactions: quick stop option 0x605A = 6, fault reaction 0x605E = 2, quick-stop
/// deceleration 0x6085, setpoint-loss extrapolation periods 0x2070), NMT start, then the CiA 402
/// state machine to "operation enabled" (fault reset first if needed) with the actual position as
/// the first target, so nothing moves. SDO timeouts and aborts are errors naming the node, object
/// and abort code.
///
/// Cycle (RT): read_joints_rt() sends SYNC and collects the twelve TPDOs until the deadline (a
/// fraction of the period); send_setpoint_rt() sends the six RPDOs. Positions are drive counts
/// converted with counts per revolution and gear ratio from config. The joint sample's stamp is
/// the SYNC instant (the drives sample on SYNC), on CLOCK_MONOTONIC.
///
/// A missing setpoint: a drive that gets no new setpoint for a period (the loop skipped a slot)
/// extrapolates for 0x2070 periods, then brakes on 0x6085 to rest (docs/target.md). Its TPDO2
/// tells where its setpoint generator went; when that is not the last target sent, the sample
/// says so (JointSample::drives_moved_on) and the loop's next setpoint continues from there. A
/// setpoint the master could only send after the next period began is not sent (it would be
/// applied a period late: a jump), nor one in a cycle without every drive's TPDO2 (a drive's
/// state unknown): the drives' reaction covers that period.
///
/// Defence in depth: a setpoint that is not finite, outside a joint's position limits, or a
/// step from the drive's current setpoint faster than the joint's velocity limit is never turned
/// into counts: the last target is held, the drives get quick stop (they brake on their ramp
/// from their own setpoint), and it is a fault naming the joint (kSetpointRejected).
///
/// Supervision: heartbeat consumer per node; EMCY decoded (code and register, named); missed
/// TPDOs counted per node, the configured number in a row is a fault; CAN error frames, bus-off
/// and a link that went down are faults; a drive leaving "operation enabled" is a fault. Bad
/// frames (wrong DLC, unexpected COB-IDs, stray SDO replies) are counted, never fatal. After a
/// fault every drive gets quick stop (controlword 0x0002, the target held), so the drives brake
/// by their own quick-stop ramp: never a jump. read_joints_rt() then returns kFault.

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>

#include "linetrack/drivers/can/can_bus.hpp"
#include "linetrack/drivers/canopen/canopen.hpp"
#include "linetrack/drivers/robot_interface.hpp"

namespace linetrack::drivers::canopen {

/// A start-up failure (setup only): names the node, the object and what went wrong.
class CanopenError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr double kNoLimit = std::numeric_limits<double>::infinity();
/// What a SYNC may take on the wire after the master's send returned (a frame in progress,
/// then its own): the drives' window begins at most this much after the master's stamp.
inline constexpr std::chrono::nanoseconds kSyncWireMargin{200'000};

struct MasterConfig {
  std::array<std::uint8_t, kJoints> node_ids{1, 2, 3, 4, 5, 6};
  std::array<double, kJoints> counts_per_rev{};  ///< encoder counts per motor revolution
  std::array<double, kJoints> gear_ratio{};      ///< motor revolutions per joint revolution
  std::chrono::nanoseconds period{4'000'000};
  double tpdo_deadline_fraction = 0.5;  ///< of the period after SYNC
  /// The synchronous window (0x1007) written to every drive, as a part of the period: a report
  /// is sent and a setpoint taken only inside it after its SYNC. Above the TPDO deadline: the
  /// setpoint goes out after the reports and the cycle's computation.
  double sync_window_fraction = 0.8;
  std::uint32_t missed_tpdo_limit = 3;  ///< in a row: fault
  std::uint16_t heartbeat_ms = 50;
  std::uint16_t heartbeat_timeout_ms = 150;
  std::chrono::milliseconds sdo_timeout{200};
  std::chrono::milliseconds boot_timeout{3000};
  /// The drives' quick-stop deceleration (0x6085), also their ramp after a lost setpoint; at
  /// most every joint's acceleration limit.
  double quick_stop_decel_rad_s2 = 8.0;
  /// Periods a drive extrapolates a missing setpoint before it brakes (0x2070).
  std::uint8_t extrapolation_periods = 2;
  /// Joint limits of the defence in depth (the robot's, not the loop's narrower ones).
  std::array<double, kJoints> position_min{-kNoLimit, -kNoLimit, -kNoLimit,
                                           -kNoLimit, -kNoLimit, -kNoLimit};
  std::array<double, kJoints> position_max{kNoLimit, kNoLimit, kNoLimit,
                                           kNoLimit, kNoLimit, kNoLimit};
  std::array<double, kJoints> velocity_max{kNoLimit, kNoLimit, kNoLimit,
                                           kNoLimit, kNoLimit, kNoLimit};
  /// Fault injection (tests of the tests): at this cycle joint 1's target goes out
  /// inject_jump_rad off, past every check, as a conversion bug would; -1: never.
  std::int64_t inject_jump_at_cycle = -1;
  double inject_jump_rad = 0.01;
};

enum class MasterFault : std::uint8_t {
  kNone,
  kTpdoMissing,
  kEmergency,
  kHeartbeatLost,
  kBusOff,
  kCanError,
  kSendFailed,
  kDriveLeftOperation,
  kSetpointRejected,
};

/// Why the defence in depth refused a setpoint.
enum class SetpointRejection : std::uint8_t { kNone, kNotFinite, kOutOfRange, kTooFast };
const char* to_string(SetpointRejection r) noexcept;
const char* to_string(MasterFault f) noexcept;

struct NodeStats {
  std::uint64_t tpdo_received = 0;
  std::uint64_t tpdo_missed = 0;
  std::uint64_t tpdo_late = 0;  ///< arrived after the deadline (found at the next cycle)
  /// Arrived in this cycle's window but also inside the window of the SYNC before, from a node
  /// that had not answered that one: it may be its late answer, so not taken for this SYNC's.
  std::uint64_t tpdo_uncertain = 0;
  std::uint32_t missed_in_a_row = 0;
  std::uint64_t emcy = 0;
  std::uint16_t last_emcy_code = 0;
  std::uint8_t last_emcy_register = 0;
  std::uint64_t heartbeats = 0;
  std::uint16_t statusword = 0;
};

struct MasterStats {
  std::uint64_t cycles = 0;
  std::uint64_t bad_frames = 0;  ///< wrong DLC, unexpected COB-ID, stray SDO replies
  std::uint64_t error_frames = 0;
  std::array<NodeStats, kJoints> node{};
  MasterFault fault = MasterFault::kNone;
  int fault_joint = -1;  ///< 0-based, -1: the bus
  std::uint32_t fault_missed_in_a_row = 0;
  std::int64_t fault_cycle = -1;
  /// Cycles in which the drives were found to have moved on without our setpoint (their
  /// missing-setpoint reaction) and the loop continued from their state.
  std::uint64_t drives_moved_on = 0;
  /// Setpoints not sent because the synchronous window of this cycle's SYNC had passed (the
  /// drives would discard them; their reaction covered the period).
  std::uint64_t setpoints_late = 0;
  /// Setpoints not sent because a drive's setpoint state (TPDO2) was missing that cycle.
  std::uint64_t setpoints_withheld = 0;
  /// Setpoints refused by the defence in depth (never converted to counts).
  std::uint64_t setpoints_rejected = 0;
  SetpointRejection rejection = SetpointRejection::kNone;  ///< the first one
  int rejected_joint = -1;
  double rejected_value = 0.0;
};

class Cia402Master final : public RobotInterface {
 public:
  Cia402Master(can::CanBus& bus, const can::Clock& clock, const MasterConfig& config);

  /// Setup: brings every node to "operation enabled" at its actual position. Throws
  /// CanopenError.
  void start();
  /// Setup: disable operation and stop the nodes (after a run or a fault).
  void shutdown() noexcept;

  DriverStatus read_joints_rt(JointSample& sample) noexcept override;
  DriverStatus send_setpoint_rt(const JointSetpoint& setpoint) noexcept override;

  /// Not RT: a copy of the statistics (read after the run, or while it idles).
  [[nodiscard]] MasterStats stats() const noexcept { return stats_; }
  /// "node 3 (joint 3): TPDO missing 3 cycles in a row" etc.; empty without a fault.
  [[nodiscard]] std::string fault_text() const;
  [[nodiscard]] bool faulted() const noexcept { return stats_.fault != MasterFault::kNone; }

 private:
  /// The synchronous window as time (config_.sync_window_fraction of the period).
  [[nodiscard]] std::chrono::nanoseconds sync_window() const noexcept;
  void handle_rt(const can::CanFrame& f, bool in_window) noexcept;
  /// A report of a node that had not answered the last SYNC (@p answered_last false), stamped
  /// inside that SYNC's window: it may be that answer, so it is not taken for this SYNC's.
  [[nodiscard]] bool uncertain_rt(const can::CanFrame& f, bool answered_last) const noexcept;
  void raise_rt(MasterFault fault, int joint) noexcept;
  /// The defence in depth: raises kSetpointRejected for the first bad joint.
  void check_setpoint_rt(const JointSetpoint& setpoint) noexcept;
  [[nodiscard]] int joint_of(std::uint32_t id, std::uint32_t base) const noexcept;
  std::uint32_t sdo(std::uint8_t node, bool write, std::uint16_t index, std::uint8_t sub,
                    std::uint32_t value, std::uint8_t size);
  [[nodiscard]] double to_rad(std::size_t j, std::int32_t counts) const noexcept;
  [[nodiscard]] std::int32_t to_counts(std::size_t j, double rad) const noexcept;

  can::CanBus& bus_;
  const can::Clock& clock_;
  MasterConfig config_;
  MasterStats stats_;
  std::array<std::int32_t, kJoints> position_{};
  std::array<std::int32_t, kJoints> target_{};
  std::array<std::int32_t, kJoints> demand_{};      ///< TPDO2: position demand (counts)
  std::array<std::int32_t, kJoints> demand_vel_{};  ///< TPDO2: velocity demand (counts/s)
  std::array<bool, kJoints> got_{};
  std::array<double, kJoints> expected_vel_{};  ///< counts/s the last target implies
  std::array<bool, kJoints> got_demand_{};
  std::chrono::nanoseconds sync_time_{0};
  /// Reports inside the window of the last SYNC may answer it: taken for this SYNC's only from
  /// a node that answered the last one already (one TPDO of each kind per SYNC, in order).
  std::chrono::nanoseconds last_window_end_{0};
  std::array<bool, kJoints> answered_last_{};         ///< TPDO1 of the last SYNC came in time
  std::array<bool, kJoints> answered_last_demand_{};  ///< TPDO2 likewise
  bool unsent_ = false;  ///< the last setpoint the loop gave was not sent (late or withheld)
  std::array<std::chrono::nanoseconds, kJoints> last_heartbeat_{};
  bool started_ = false;
  bool quick_stop_sent_ = false;
};

}  // namespace linetrack::drivers::canopen
