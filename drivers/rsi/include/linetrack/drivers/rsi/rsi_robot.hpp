#pragma once
/// @file
/// The loop's robot interface over KUKA RSI: one UDP datagram each way per interpolation cycle,
/// the robot controller as the clock master.
///
/// @par The cycle
/// wait_cycle_rt() waits (bounded: 1.5 cycles after the last packet) for the robot's packet,
/// takes the newest one queued (older ones are stale: never answered), checks its sender, size,
/// content (the scanner built from the ethernet file) and IPOC, maps its kernel receive stamp
/// (SO_TIMESTAMPNS, CLOCK_REALTIME) into CLOCK_MONOTONIC and feeds the IPOC clock estimate. The
/// loop's tick is (IPOC - first IPOC) / cycle. read_joints_rt() hands the packet's axis
/// positions on; send_setpoint_rt() turns the setpoint into the correction the controller
/// expects and replies echoing the IPOC, once per packet, never to a stale one.
///
/// @par Corrections
/// The ethernet file must send ASPos (the controller's setpoint): it shows where the controller
/// is after a late reply, and every reply continues from there.
/// kAbsolute (`RSI_ON(#ABSOLUTE)`): correction = setpoint - the controller's setpoint at RSI
/// start (ASPos of the first packet); requires
/// HOLDON=1 on every correction tag (a late reply keeps the last correction; HOLDON=0 would
/// reset it and throw the arm back to the start pose). kRelative (`RSI_ON(#RELATIVE)`): the
/// increment of this cycle = setpoint - the controller's current setpoint (ASPos; the file must
/// send it), so a lost increment is made good by the next one; requires HOLDON=0 (HOLDON=1 would
/// repeat the last increment after a late reply and keep the arm moving). A correction that is
/// not finite, moves an axis by more than correction_max_step_deg from the last one sent, or
/// lies more than correction_max_total_deg from the start setpoint is never sent: the driver
/// holds (the correction that keeps the controller's setpoint, ASPos, where it is, or a zero
/// increment) and reports kFault.
///
/// @par After a late reply
/// The controller's HOLDON rule stood its setpoint still. read_joints_rt() then reports the
/// controller's setpoint and velocity (JointSample::drives_moved_on): the loop's limiter
/// continues from there, so the next correction is no jump. A robot packet that comes after its
/// cycle ran without it is answered at once: with the setpoint that cycle computed if the
/// controller took the one before (ASPos shows it), else by continuing the controller's own
/// setpoint at its velocity (RsiStats::late_extrapolated); never with a setpoint computed for a
/// controller that was elsewhere.
///
/// @par Faults
/// Counted by name (RsiStats): missing robot packets (no packet within 1.5 cycles), lost ones
/// (IPOC skipped), duplicated and reordered (IPOC not advancing), stale (a newer one was queued),
/// malformed/refused (the scanner's kinds), oversize, from a foreign sender, late replies (after
/// reply_budget), a hold the controller made (its ASPos is not our last correction), the robot's
/// own Delay count. After max_missing robot packets in a row read_joints_rt() reports kFault:
/// the loop makes its controlled stop. When packets come back after that, the driver never
/// sends a correction that jumps: it keeps holding (the run is over).
///
/// Setup (constructor, start()) throws RsiError naming the file, line and tag or the key.
/// The RT calls allocate nothing and throw nothing; their syscalls are ppoll, recvmsg, sendto
/// and clock_gettime on the driver's own socket.

#include <netinet/in.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>

#include "linetrack/drivers/cycle_grid.hpp"
#include "linetrack/drivers/cycle_source.hpp"
#include "linetrack/drivers/robot_interface.hpp"
#include "linetrack/drivers/rsi/ethernet_config.hpp"
#include "linetrack/drivers/rsi/ipoc_clock.hpp"
#include "linetrack/drivers/rsi/packet.hpp"
#include "linetrack/rt/triple_buffer.hpp"

namespace linetrack::drivers::rsi {

class RsiError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class CorrectionMode : std::uint8_t { kAbsolute, kRelative };

struct RsiRobotConfig {
  EthernetConfig ethernet;  ///< loaded from robot.rsi.config_file
  /// Where we listen: the ethernet file's IP_NUMBER unless given (e.g. 127.0.0.1 for the
  /// simulator); the port is the file's PORT.
  std::string listen_address;
  /// The controller's address: packets from any other sender are refused and never answered.
  std::string controller_address = "127.0.0.1";
  CorrectionMode mode = CorrectionMode::kAbsolute;
  std::chrono::nanoseconds period{4'000'000};  ///< the loop's (must be the robot's cycle)
  std::chrono::nanoseconds reply_budget{1'000'000};
  std::uint32_t max_missing = 10;
  std::chrono::nanoseconds connect_timeout{std::chrono::seconds(10)};
  /// The receive element whose attributes A1..A6 carry the axis corrections (`AK`), and the
  /// optional stop flag tag (`Stop`, "" for none): 0 while the loop runs, 1 once it ended.
  std::string correction_element = "AK";
  std::string stop_tag = "Stop";
  /// Our joint angle (rad) = sign x (A_deg + offset_deg) x pi / 180.
  std::array<double, kJoints> axis_sign{1, 1, 1, 1, 1, 1};
  std::array<double, kJoints> axis_offset_deg{};
  double correction_max_step_deg = 1.0;
  double correction_max_total_deg = 90.0;
};

struct RsiStats {
  std::uint64_t packets = 0;         ///< robot packets taken (answered or not)
  std::uint64_t replies = 0;         ///< replies sent
  std::uint64_t late_replies = 0;    ///< sent after reply_budget from the packet's receive stamp
  std::uint64_t missing = 0;         ///< cycles without a robot packet (1.5 cycles waited)
  std::uint64_t lost = 0;            ///< IPOCs skipped (packets that never came)
  std::uint64_t duplicated = 0;      ///< IPOC equal to the last one
  std::uint64_t reordered = 0;       ///< IPOC older than the last one
  std::uint64_t stale = 0;           ///< a newer packet was queued: not answered
  std::uint64_t irregular_ipoc = 0;  ///< an IPOC step that is not a whole number of cycles
  std::uint64_t malformed = 0;       ///< refused by the scanner (any kind but oversize)
  std::uint64_t oversize = 0;
  std::uint64_t foreign = 0;            ///< from another address than the controller's
  std::uint64_t unanswered = 0;         ///< packets the loop sent no setpoint for
  std::uint64_t late_packets = 0;       ///< came after their cycle ran without them (answered late)
  std::uint64_t refused_setpoints = 0;  ///< not finite or beyond the correction limits: held
  std::uint64_t controller_holds = 0;   ///< the controller's setpoint was not the loop's last
  /// late packets answered by continuing the controller's own setpoint (ASPos at its velocity),
  /// not with the loop's pending setpoint: that one would have jumped
  std::uint64_t late_extrapolated = 0;
  std::int64_t robot_delay = 0;  ///< the robot's own Delay count, last packet
  std::uint32_t max_consecutive_missing = 0;
  bool stopped_by_missing = false;  ///< max_missing reached: the loop stopped
  /// The last refusal of the scanner, for the report ("AIPos.A3: bad value at byte 57").
  ScanError last_scan_error;
  /// Receive -> reply latency (ns): histogram bins of 10 us up to 10 ms, the last catches all.
  static constexpr std::size_t kLatencyBins = 1001;
  std::array<std::uint32_t, kLatencyBins> latency_bins{};
  std::chrono::nanoseconds latency_max{0};
  [[nodiscard]] double latency_percentile_us(double p) const noexcept;
};

class RsiRobot final : public RobotInterface, public CycleSource {
 public:
  /// Opens and binds the socket (SO_TIMESTAMPNS). Throws RsiError: a correction element or stop
  /// tag the file does not have, a receive element the driver cannot fill, a HOLDON that the
  /// mode forbids, a relative mode without ASPos, a bad address, a port in use.
  explicit RsiRobot(const RsiRobotConfig& config);
  ~RsiRobot() override;
  RsiRobot(const RsiRobot&) = delete;
  RsiRobot& operator=(const RsiRobot&) = delete;

  /// Setup: waits up to connect_timeout for the robot's first packets and answers them with a
  /// zero correction; checks that the IPOC advances by the loop's period (else RsiError naming
  /// loop.period_s and the robot's cycle); records the start setpoint. Then a set-up thread
  /// (`lt-rsi-setup`) answers every packet with a zero correction until the loop's first
  /// wait_cycle_rt() takes the socket over (an atomic hand-over, bounded by 1 ms): the
  /// controller counts no late replies while the application sets up. Until then
  /// read_joints_rt() gives the newest packet's axes (under a mutex: set-up time only).
  void start();

  /// The loop's clock: the next robot packet (bounded wait: 1.5 cycles after the last one).
  /// tick = (IPOC - first IPOC) / cycle; a cycle without a packet gets the next tick. A packet
  /// that comes after its cycle ran without it is answered at once (late, counted; see "After a
  /// late reply"), and the wait goes on. RT-safe.
  CycleWake wait_cycle_rt() noexcept override;

  DriverStatus read_joints_rt(JointSample& sample) noexcept override;
  DriverStatus send_setpoint_rt(const JointSetpoint& setpoint) noexcept override;

  /// Between two loops on one RSI session (the passes of `experiment table1`, the move back to
  /// their start): the set-up thread answers every packet with a hold again (the controller's
  /// setpoint kept where it stands) until the next loop's first wait_cycle_rt() takes the socket
  /// over, so the controller counts no late replies while the application prepares the next
  /// loop. Call once the loop's thread has ended (joined), the arm at rest. Not RT. Returns false
  /// (nothing started) after finish() or a fault: the session is over.
  bool park();

  /// The loop ended: the next packets (at most @p packets, bounded by 1.5 cycles each) get the
  /// last correction held (or zero increments) with the stop flag set. Not RT (end of run).
  void finish(int packets = 3) noexcept;

  /// From the loop's thread, or after it (and while no set-up thread runs: not while parked).
  [[nodiscard]] const RsiStats& stats() const noexcept { return stats_; }
  [[nodiscard]] const IpocClock& ipoc_clock() const noexcept { return clock_; }
  /// The IPOC -> CLOCK_MONOTONIC mapping, published with every robot packet taken (by the loop
  /// or the set-up thread) for one other thread (the camera trigger's, which fires on the
  /// robot's grid): the newest one into @p out if one came since the last call, else false and
  /// @p out unchanged. Wait-free on both sides (a triple buffer); one consumer thread only.
  bool take_clock_mapping(IpocMapping& out) noexcept;
  /// The loop's slots on the robot's clock: slot n (the n-th cycle since the loop's first wake
  /// after the set-up thread or a park handed the socket over: the executive's slot n) begins
  /// at CLOCK_MONOTONIC of its IPOC on the current mapping, the drift that of the robot's clock.
  /// What the camera trigger plans its pulses on (Trigger::follow_rt), so that the exposures
  /// keep their phase to the robot's joint samples. Loop thread; RT-safe.
  [[nodiscard]] CycleGrid cycle_grid() const noexcept override;
  [[nodiscard]] const RsiRobotConfig& config() const noexcept { return config_; }
  /// The fault in words (empty: none). Not RT.
  [[nodiscard]] std::string fault_text() const;

 private:
  enum class Receive : std::uint8_t { kPacket, kTimeout, kRefused };
  Receive receive_one(std::chrono::nanoseconds deadline, bool wait) noexcept;
  bool take_packet() noexcept;  // after a kPacket: sequence checks; false: not taken
  std::size_t write_reply(std::span<const double> corrections_deg, bool stop) noexcept;
  void send_hold_rt() noexcept;
  void answer_late_rt(std::int64_t tick) noexcept;
  [[nodiscard]] std::array<double, kJoints> controller_velocity_deg_s() const noexcept;
  static bool same_setpoint(const std::array<double, kJoints>& a,
                            const std::array<double, kJoints>& b) noexcept;
  [[nodiscard]] std::chrono::nanoseconds now() const noexcept;
  void keep_alive() noexcept;
  // The newest packet's axes as the set-up pose (the caller holds setup_mutex_ or no other
  // thread runs).
  void note_setup_pose() noexcept;
  void take_over_rt() noexcept;

  RsiRobotConfig config_;
  RobotPacketScanner scanner_;
  ReplyWriter writer_;
  int fd_ = -1;
  sockaddr_in controller_{};
  std::int64_t period_ms_ = 4;
  std::array<int, kJoints> slot_{};  // reply slot of A1..A6
  int stop_slot_ = -1;
  std::array<double, 16> values_{};  // reply values by slot (max receive elements)

  // The packet in hand (received, scanned) and the one being read.
  std::array<char, kMaxDatagramBytes + 1> rx_{};
  RobotPacket incoming_;
  RobotPacket current_;
  sockaddr_in current_from_{};
  sockaddr_in incoming_from_{};
  std::chrono::nanoseconds incoming_stamp_{0};
  std::chrono::nanoseconds current_stamp_{0};
  bool have_current_ = false;  // current_ is this cycle's packet, not yet answered
  bool joints_fresh_ = false;  // current_ not yet read by read_joints_rt
  bool finished_ = false;
  std::int64_t ipoc0_ = 0;
  std::int64_t last_ipoc_ = 0;
  std::int64_t answered_ipoc_ = 0;  // the IPOC of the last packet replied to
  std::int64_t last_tick_ = -1;
  std::int64_t loop_tick0_ = 0;      // the driver's tick of the loop's slot 0
  bool loop_tick0_pending_ = false;  // set by a take-over: the next wake is slot 0
  std::chrono::nanoseconds last_rx_{0};
  std::uint32_t consecutive_missing_ = 0;
  bool faulted_ = false;

  std::array<double, kJoints> start_deg_{};      // controller setpoint at RSI start
  std::array<double, kJoints> last_sent_deg_{};  // absolute: last correction sent
  std::array<double, kJoints> previous_aspos_deg_{};
  std::int64_t previous_ipoc_ = 0;
  std::array<double, kJoints> last_computed_deg_{};  // the loop's last setpoint, sent or not
  bool computed_since_read_ = false;
  JointSetpoint pending_;  // the setpoint of a cycle that ran without its packet
  std::array<double, kJoints> pending_base_deg_{};  // the setpoint computed before pending_
  bool has_pending_ = false;
  std::int64_t pending_tick_ = -1;
  RsiStats stats_;
  IpocClock clock_;
  // Its producer is whoever takes packets: the set-up thread or the loop, never both at once
  // (handover_/keeper_done_ and the thread's start and join order them).
  rt::TripleBuffer<IpocMapping> published_clock_;

  // The set-up thread between start() and the loop's first cycle.
  std::thread keeper_;
  bool keeper_running_ = false;
  std::atomic<bool> handover_{false};
  std::atomic<bool> keeper_done_{false};
  std::mutex setup_mutex_;
  std::array<double, kJoints> setup_axes_deg_{};
  // The controller's setpoint (ASPos) while no loop runs: the arm's actual axes trail it after
  // a loop ended, and the next loop must start from the setpoint, not from them (a jump).
  std::array<double, kJoints> setup_setpoint_deg_{};
  bool setup_has_setpoint_ = false;
  std::chrono::nanoseconds setup_stamp_{0};
  bool setup_have_ = false;
};

[[nodiscard]] const char* to_string(CorrectionMode m) noexcept;

}  // namespace linetrack::drivers::rsi
