#include "linetrack/drivers/canopen/cia402_master.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>

namespace linetrack::drivers::canopen {
namespace {
/// Frames read at most per drain of the receive queue.
constexpr int kMaxDrainFrames = 64;
}  // namespace

using can::CanFrame;

const char* to_string(MasterFault f) noexcept {
  switch (f) {
    case MasterFault::kNone:
      return "none";
    case MasterFault::kTpdoMissing:
      return "TPDO missing";
    case MasterFault::kEmergency:
      return "emergency (EMCY)";
    case MasterFault::kHeartbeatLost:
      return "heartbeat lost";
    case MasterFault::kBusOff:
      return "bus-off / link down";
    case MasterFault::kCanError:
      return "CAN error frame";
    case MasterFault::kSendFailed:
      return "send failed";
    case MasterFault::kDriveLeftOperation:
      return "drive left operation enabled";
    case MasterFault::kSetpointRejected:
      return "setpoint rejected";
  }
  return "?";
}

const char* to_string(SetpointRejection r) noexcept {
  switch (r) {
    case SetpointRejection::kNone:
      return "none";
    case SetpointRejection::kNotFinite:
      return "not finite";
    case SetpointRejection::kOutOfRange:
      return "outside the joint's position limits";
    case SetpointRejection::kTooFast:
      return "a step faster than the joint's velocity limit";
  }
  return "?";
}

Cia402Master::Cia402Master(can::CanBus& bus, const can::Clock& clock, const MasterConfig& config)
    : bus_(bus), clock_(clock), config_(config) {}

int Cia402Master::joint_of(std::uint32_t id, std::uint32_t base) const noexcept {
  for (std::size_t j = 0; j < kJoints; ++j) {
    if (id == base + config_.node_ids[j]) {
      return static_cast<int>(j);
    }
  }
  return -1;
}

double Cia402Master::to_rad(std::size_t j, std::int32_t counts) const noexcept {
  return static_cast<double>(counts) / (config_.counts_per_rev[j] * config_.gear_ratio[j]) * 2.0 *
         std::numbers::pi;
}

std::int32_t Cia402Master::to_counts(std::size_t j, double rad) const noexcept {
  const double c =
      rad / (2.0 * std::numbers::pi) * config_.counts_per_rev[j] * config_.gear_ratio[j];
  // Callers check first (send_setpoint_rt's defence); never a position from a non-number.
  return static_cast<std::int32_t>(std::llround(std::clamp(c, -2147483648.0, 2147483647.0)));
}

std::uint32_t Cia402Master::sdo(std::uint8_t node, bool write, std::uint16_t index,
                                std::uint8_t sub, std::uint32_t value, std::uint8_t size) {
  auto where = [&] {
    std::ostringstream os;
    os << "CANopen node " << int(node) << ": SDO " << (write ? "write" : "read") << " 0x"
       << std::hex << index << ":" << std::dec << int(sub);
    return os.str();
  };
  const CanFrame req =
      write ? sdo_download(node, index, sub, value, size) : sdo_upload(node, index, sub);
  if (!bus_.send_rt(req)) {
    throw CanopenError(where() + ": cannot send (interface down?)");
  }
  const auto deadline = clock_.now() + config_.sdo_timeout;
  while (true) {
    const auto left = deadline - clock_.now();
    CanFrame f;
    if (left.count() <= 0 || !bus_.receive_rt(f, left)) {
      throw CanopenError(where() + ": no reply within " +
                         std::to_string(config_.sdo_timeout.count()) + " ms");
    }
    if (f.error || f.id != kSdoTxBase + node) {
      handle_rt(f, false);  // heartbeats, boot-ups, EMCY meanwhile
      continue;
    }
    const SdoReply r = decode_sdo_reply(f);
    if (r.index != index || r.sub != sub) {
      ++stats_.bad_frames;
      continue;
    }
    switch (r.kind) {
      case SdoReply::Kind::kAbort: {
        std::ostringstream os;
        os << where() << ": aborted, code 0x" << std::hex << r.value << std::dec << " ("
           << sdo_abort_name(r.value) << ")";
        throw CanopenError(os.str());
      }
      case SdoReply::Kind::kDownloadOk:
        if (write) {
          return 0;
        }
        break;
      case SdoReply::Kind::kUploadOk:
        if (!write) {
          return r.value;
        }
        break;
      case SdoReply::Kind::kMalformed:
        break;
    }
    throw CanopenError(where() + ": malformed reply (command byte 0x" + [&] {
      std::ostringstream os;
      os << std::hex << int(f.data[0]);
      return os.str();
    }() + ")");
  }
}

void Cia402Master::start() {
  stats_ = MasterStats{};
  quick_stop_sent_ = false;
  // A window that reached the next SYNC could not tell a late report from the next one.
  if (sync_window() + kSyncWireMargin >= config_.period ||
      config_.sync_window_fraction <= config_.tpdo_deadline_fraction) {
    throw CanopenError("CANopen: synchronous window " + std::to_string(sync_window().count()) +
                       " ns must lie between the TPDO deadline and the period less " +
                       std::to_string(kSyncWireMargin.count()) + " ns");
  }
  sync_time_ = std::chrono::nanoseconds(0);
  answered_last_.fill(false);
  answered_last_demand_.fill(false);
  if (!bus_.send_rt(nmt_frame(NmtCommand::kResetCommunication, 0))) {
    throw CanopenError("CANopen: cannot send NMT reset communication (interface down?)");
  }
  std::array<bool, kJoints> booted{};
  const auto deadline = clock_.now() + config_.boot_timeout;
  while (!std::all_of(booted.begin(), booted.end(), [](bool b) { return b; })) {
    const auto left = deadline - clock_.now();
    CanFrame f;
    if (left.count() <= 0 || !bus_.receive_rt(f, left)) {
      std::string missing;
      for (std::size_t j = 0; j < kJoints; ++j) {
        if (!booted[j]) {
          missing.push_back(' ');  // not `" " + ...`: GCC 12 reports a false -Wrestrict
          missing.append(std::to_string(config_.node_ids[j]));
        }
      }
      throw CanopenError("CANopen: no boot-up within " +
                         std::to_string(config_.boot_timeout.count()) + " ms from node(s)" +
                         missing);
    }
    const int j = f.error ? -1 : joint_of(f.id, kHeartbeatBase);
    if (j >= 0 && f.dlc == 1 && f.data[0] == static_cast<std::uint8_t>(NmtState::kBootUp)) {
      booted[static_cast<std::size_t>(j)] = true;
    }
  }
  const auto period_us = config_.period.count() / 1000;
  // Interpolation period: value x 10^exponent s; 0.1 ms units up to 25.5 ms, else ms.
  const bool fine = period_us % 100 == 0 && period_us / 100 <= 255;
  const auto ip_value = static_cast<std::uint32_t>(fine ? period_us / 100 : period_us / 1000);
  const std::uint32_t ip_exp = static_cast<std::uint8_t>(static_cast<std::int8_t>(fine ? -4 : -3));
  for (std::size_t j = 0; j < kJoints; ++j) {
    const std::uint8_t n = config_.node_ids[j];
    sdo(n, true, kHeartbeatProducer, 0, config_.heartbeat_ms, 2);
    sdo(n, true, kSyncWindowLength, 0, static_cast<std::uint32_t>(sync_window().count() / 1000), 4);
    sdo(n, true, kModesOfOperation, 0, static_cast<std::uint8_t>(kModeCsp), 1);
    sdo(n, true, kInterpolationPeriod, 1, ip_value, 1);
    sdo(n, true, kInterpolationPeriod, 2, ip_exp, 1);
    // RPDO1: controlword + target position, taken on SYNC.
    sdo(n, true, 0x1400, 1, 0x80000000U | (kRpdo1Base + n), 4);
    sdo(n, true, 0x1600, 0, 0, 1);
    sdo(n, true, 0x1600, 1, 0x60400010, 4);
    sdo(n, true, 0x1600, 2, 0x607A0020, 4);
    sdo(n, true, 0x1600, 0, 2, 1);
    sdo(n, true, 0x1400, 2, 1, 1);
    sdo(n, true, 0x1400, 1, kRpdo1Base + n, 4);
    // TPDO1: statusword + position actual, on every SYNC.
    sdo(n, true, 0x1800, 1, 0x80000000U | (kTpdo1Base + n), 4);
    sdo(n, true, 0x1A00, 0, 0, 1);
    sdo(n, true, 0x1A00, 1, 0x60410010, 4);
    sdo(n, true, 0x1A00, 2, 0x60640020, 4);
    sdo(n, true, 0x1A00, 0, 2, 1);
    sdo(n, true, 0x1800, 2, 1, 1);
    sdo(n, true, 0x1800, 1, kTpdo1Base + n, 4);
    // TPDO2: position demand + velocity demand, on every SYNC: where the drive's own setpoint
    // generator is (it differs from the last target after the drive ran its missing-setpoint
    // reaction).
    sdo(n, true, 0x1801, 1, 0x80000000U | (kTpdo2Base + n), 4);
    sdo(n, true, 0x1A01, 0, 0, 1);
    sdo(n, true, 0x1A01, 1, 0x60620020, 4);
    sdo(n, true, 0x1A01, 2, 0x606B0020, 4);
    sdo(n, true, 0x1A01, 0, 2, 1);
    sdo(n, true, 0x1801, 2, 1, 1);
    sdo(n, true, 0x1801, 1, kTpdo2Base + n, 4);
    // The reactions: quick stop brakes on the quick-stop ramp and stays there, a fault brakes
    // on the same ramp; a missing setpoint is extrapolated, then braked on that ramp.
    const double counts_per_rad =
        config_.counts_per_rev[j] * config_.gear_ratio[j] / (2.0 * std::numbers::pi);
    sdo(n, true, kQuickStopOption, 0, static_cast<std::uint16_t>(kQuickStopRampStay), 2);
    sdo(n, true, kFaultReactionOption, 0, static_cast<std::uint16_t>(kFaultReactionQuickStopRamp),
        2);
    sdo(n, true, kQuickStopDecel, 0,
        static_cast<std::uint32_t>(
            std::llround(std::min(config_.quick_stop_decel_rad_s2 * counts_per_rad, 4294967295.0))),
        4);
    sdo(n, true, kSetpointLossExtrapolation, 0, config_.extrapolation_periods, 1);
  }
  if (!bus_.send_rt(nmt_frame(NmtCommand::kStart, 0))) {
    throw CanopenError("CANopen: cannot send NMT start (interface down?)");
  }
  for (std::size_t j = 0; j < kJoints; ++j) {
    const std::uint8_t n = config_.node_ids[j];
    auto state = [&] {
      return drive_state(static_cast<std::uint16_t>(sdo(n, false, kStatusword, 0, 0, 0)));
    };
    if (state() == DriveState::kFault) {
      sdo(n, true, kControlword, 0, kCwFaultReset, 2);
    }
    // The actual position becomes the target before the drive is enabled: nothing jumps.
    position_[j] = static_cast<std::int32_t>(sdo(n, false, kPositionActual, 0, 0, 0));
    target_[j] = position_[j];
    demand_[j] = target_[j];
    demand_vel_[j] = 0;
    expected_vel_[j] = 0.0;
    unsent_ = false;
    sdo(n, true, kTargetPosition, 0, static_cast<std::uint32_t>(target_[j]), 4);
    for (const auto& [cw, want] : {std::pair{kCwShutdown, DriveState::kReadyToSwitchOn},
                                   std::pair{kCwSwitchOn, DriveState::kSwitchedOn},
                                   std::pair{kCwEnableOperation, DriveState::kOperationEnabled}}) {
      sdo(n, true, kControlword, 0, cw, 2);
      const DriveState s = state();
      if (s != want) {
        throw CanopenError("CANopen node " + std::to_string(n) + ": CiA 402 state '" +
                           to_string(s) + "' after controlword " + std::to_string(cw) +
                           ", expected '" + to_string(want) + "'");
      }
    }
    last_heartbeat_[j] = clock_.now();
  }
  started_ = true;
}

void Cia402Master::shutdown() noexcept {
  if (!started_) {
    return;
  }
  // By SDO, which takes effect at once (an RPDO would wait for a SYNC): disable operation, or
  // leave the drives in quick stop after a fault.
  for (std::size_t j = 0; j < kJoints && !quick_stop_sent_; ++j) {
    try {
      (void)sdo(config_.node_ids[j], true, kControlword, 0, kCwSwitchOn, 2);
    } catch (const CanopenError&) {  // NOLINT(bugprone-empty-catch): best effort at the end
    }
  }
  started_ = false;
}

void Cia402Master::raise_rt(MasterFault fault, int joint) noexcept {
  if (stats_.fault == MasterFault::kNone) {
    stats_.fault = fault;
    stats_.fault_joint = joint;
    stats_.fault_cycle = static_cast<std::int64_t>(stats_.cycles);
    stats_.fault_missed_in_a_row =
        joint >= 0 ? stats_.node[static_cast<std::size_t>(joint)].missed_in_a_row : 0;
  }
}

std::chrono::nanoseconds Cia402Master::sync_window() const noexcept {
  return std::chrono::nanoseconds(static_cast<std::int64_t>(
      std::llround(config_.sync_window_fraction * static_cast<double>(config_.period.count()))));
}

bool Cia402Master::uncertain_rt(const CanFrame& f, bool answered_last) const noexcept {
  return !answered_last && f.stamp.count() != 0 && f.stamp <= last_window_end_;
}

void Cia402Master::handle_rt(const CanFrame& f, bool in_window) noexcept {
  if (f.error) {
    ++stats_.error_frames;
    raise_rt(bus_.link_down() ? MasterFault::kBusOff : MasterFault::kCanError, -1);
    return;
  }
  if (int j = joint_of(f.id, kTpdo1Base); j >= 0) {
    auto& n = stats_.node[static_cast<std::size_t>(j)];
    if (f.dlc != 6) {
      ++stats_.bad_frames;
      return;
    }
    if (!in_window) {
      ++n.tpdo_late;  // belongs to an earlier SYNC
      return;
    }
    if (uncertain_rt(f, answered_last_[static_cast<std::size_t>(j)])) {
      ++n.tpdo_uncertain;
      return;
    }
    n.statusword = get_u16(f, 0);
    position_[static_cast<std::size_t>(j)] = static_cast<std::int32_t>(get_u32(f, 2));
    got_[static_cast<std::size_t>(j)] = true;
    ++n.tpdo_received;
    return;
  }
  if (int j = joint_of(f.id, kTpdo2Base); j >= 0) {
    if (f.dlc != 8) {
      ++stats_.bad_frames;
      return;
    }
    if (!in_window) {
      ++stats_.node[static_cast<std::size_t>(j)].tpdo_late;
      return;
    }
    if (uncertain_rt(f, answered_last_demand_[static_cast<std::size_t>(j)])) {
      ++stats_.node[static_cast<std::size_t>(j)].tpdo_uncertain;
      return;
    }
    demand_[static_cast<std::size_t>(j)] = static_cast<std::int32_t>(get_u32(f, 0));
    demand_vel_[static_cast<std::size_t>(j)] = static_cast<std::int32_t>(get_u32(f, 4));
    got_demand_[static_cast<std::size_t>(j)] = true;
    return;
  }
  if (int j = joint_of(f.id, kHeartbeatBase); j >= 0) {
    if (f.dlc != 1) {
      ++stats_.bad_frames;
      return;
    }
    ++stats_.node[static_cast<std::size_t>(j)].heartbeats;
    last_heartbeat_[static_cast<std::size_t>(j)] = f.stamp.count() > 0 ? f.stamp : clock_.now();
    return;
  }
  if (int j = joint_of(f.id, kEmcyBase); j >= 0) {
    if (f.dlc != 8) {
      ++stats_.bad_frames;
      return;
    }
    auto& n = stats_.node[static_cast<std::size_t>(j)];
    ++n.emcy;
    n.last_emcy_code = get_u16(f, 0);
    n.last_emcy_register = f.data[2];
    if (n.last_emcy_code != 0) {  // 0x0000: error reset
      raise_rt(MasterFault::kEmergency, j);
    }
    return;
  }
  ++stats_.bad_frames;  // stray SDO replies, foreign COB-IDs
}

DriverStatus Cia402Master::read_joints_rt(JointSample& sample) noexcept {
  if (!started_) {
    return DriverStatus::kNoData;
  }
  ++stats_.cycles;
  CanFrame f;
  // What arrived since the last cycle: heartbeats, EMCY, late TPDOs. Bounded: a node flooding
  // the bus cannot keep the cycle reading (the rest waits for the next cycle).
  for (int n = 0; n < kMaxDrainFrames && bus_.receive_rt(f, std::chrono::nanoseconds(0)); ++n) {
    handle_rt(f, false);
  }
  answered_last_ = got_;
  answered_last_demand_ = got_demand_;
  last_window_end_ = sync_time_.count() == 0 ? std::chrono::nanoseconds(0)
                                             : sync_time_ + sync_window() + kSyncWireMargin;
  got_.fill(false);
  got_demand_.fill(false);
  // The SYNC goes out between these two stamps. Replies count from the first (none can come
  // earlier), the deadline from the second: a loop preempted before the send (an emulator
  // stall, seen in the target under load) must not shorten the drives' window.
  const auto before_sync = clock_.now();
  if (!bus_.send_rt(sync_frame())) {
    raise_rt(bus_.link_down() ? MasterFault::kBusOff : MasterFault::kSendFailed, -1);
  }
  const auto sync_time = clock_.now();
  sync_time_ = sync_time;
  const auto deadline =
      sync_time +
      std::chrono::nanoseconds(static_cast<std::int64_t>(
          config_.tpdo_deadline_fraction * static_cast<double>(config_.period.count())));
  auto all_in = [this] {
    return std::all_of(got_.begin(), got_.end(), [](bool b) { return b; }) &&
           std::all_of(got_demand_.begin(), got_demand_.end(), [](bool b) { return b; });
  };
  while (!all_in()) {
    const auto left = deadline - clock_.now();
    if (left.count() <= 0 || !bus_.receive_rt(f, left)) {
      // Deadline passed. The loop itself may have been delayed past it (preempted): frames
      // already queued whose receive stamp is inside the window still count, later ones not.
      for (int n = 0; n < kMaxDrainFrames && bus_.receive_rt(f, std::chrono::nanoseconds(0)); ++n) {
        handle_rt(f, f.stamp.count() != 0 && f.stamp >= before_sync && f.stamp <= deadline);
      }
      break;
    }
    // A TPDO stamped before this SYNC answers an earlier one (late): not this cycle's.
    handle_rt(f, f.stamp.count() == 0 || f.stamp >= before_sync);
  }
  bool all = true;
  const auto now = clock_.now();
  for (std::size_t j = 0; j < kJoints; ++j) {
    auto& n = stats_.node[j];
    if (got_[j] && got_demand_[j]) {
      n.missed_in_a_row = 0;
      const DriveState s = drive_state(n.statusword);
      if (s != DriveState::kOperationEnabled && !quick_stop_sent_) {
        raise_rt(MasterFault::kDriveLeftOperation, static_cast<int>(j));
      }
    } else {
      all = false;
      ++n.tpdo_missed;
      if (++n.missed_in_a_row >= config_.missed_tpdo_limit) {
        raise_rt(MasterFault::kTpdoMissing, static_cast<int>(j));
      }
    }
    if (now - last_heartbeat_[j] > std::chrono::milliseconds(config_.heartbeat_timeout_ms)) {
      raise_rt(MasterFault::kHeartbeatLost, static_cast<int>(j));
    }
  }
  if (bus_.link_down()) {
    raise_rt(MasterFault::kBusOff, -1);
  }
  sample.stamp = sync_time;
  for (std::size_t j = 0; j < kJoints; ++j) {
    sample.position[j] = to_rad(j, position_[j]);
  }
  // A drive whose setpoint generator is not at the last target we sent, or not at the velocity
  // that target implied, ran periods without our setpoint (its missing-setpoint reaction): the
  // loop continues from where it is. The position is exact in counts (a drive that took our
  // target reports it unchanged), the velocity within one count per period (the drive's demand
  // before our target was reported rounded to counts). After a fault the drives brake on their
  // own and our targets are held: nothing to continue.
  sample.drives_moved_on = false;
  if (!faulted() && !quick_stop_sent_) {
    const double tolerance = 1e9 / static_cast<double>(config_.period.count()) + 2.0;
    for (std::size_t j = 0; j < kJoints; ++j) {
      const bool moved = demand_[j] != target_[j] || std::abs(static_cast<double>(demand_vel_[j]) -
                                                              expected_vel_[j]) > tolerance;
      sample.drives_moved_on = sample.drives_moved_on || (got_demand_[j] && moved);
    }
  }
  sample.has_demand = !faulted() && !quick_stop_sent_ &&
                      std::all_of(got_demand_.begin(), got_demand_.end(), [](bool b) { return b; });
  // After a setpoint we did not send, the loop's state is ahead of the drives' in any case.
  sample.drives_moved_on = sample.drives_moved_on || (sample.has_demand && unsent_);
  stats_.drives_moved_on += sample.drives_moved_on ? 1 : 0;
  sample.moved_periods = 0.0;
  if (sample.drives_moved_on) {
    // Along the fastest joint (the others' ratios are the same on a path, noisier when slow).
    double fastest = 0.0;
    for (std::size_t j = 0; j < kJoints; ++j) {
      const double v = expected_vel_[j] * static_cast<double>(config_.period.count()) * 1e-9;
      if (got_demand_[j] && std::abs(v) > std::max(fastest, 1.0)) {
        fastest = std::abs(v);
        sample.moved_periods = std::max(0.0, static_cast<double>(demand_[j] - target_[j]) / v);
      }
    }
  }
  if (sample.has_demand || sample.drives_moved_on) {
    for (std::size_t j = 0; j < kJoints; ++j) {
      sample.demand_position[j] = to_rad(j, got_demand_[j] ? demand_[j] : target_[j]);
      sample.demand_velocity[j] = got_demand_[j] ? to_rad(j, demand_vel_[j]) : 0.0;
    }
  }
  if (faulted()) {
    return DriverStatus::kFault;
  }
  // One cycle without a node's TPDO: no sample this cycle (the loop holds its history).
  return all ? DriverStatus::kOk : DriverStatus::kNoData;
}

DriverStatus Cia402Master::send_setpoint_rt(const JointSetpoint& setpoint) noexcept {
  if (!started_) {
    return DriverStatus::kNoData;
  }
  if (!faulted()) {
    if (clock_.now() - sync_time_ >= sync_window()) {
      // The window of this cycle's SYNC has passed: the drives would discard this setpoint
      // (had they taken it, it would be a period late: a jump). Their missing-setpoint reaction
      // covers this period; the next cycle continues from where it takes them (TPDO2). A
      // preemption between this check and the send is caught by the drives' own window.
      ++stats_.setpoints_late;
      unsent_ = true;
      return DriverStatus::kNoData;
    }
    if (!std::all_of(got_demand_.begin(), got_demand_.end(), [](bool b) { return b; })) {
      // A drive's setpoint state is unknown this cycle (its TPDO2 missed the deadline): after
      // a stall it may have moved on, and this setpoint could be a jump for it. Not sent: the
      // drives' missing-setpoint reaction covers the period, the next complete cycle continues
      // from where it took them.
      ++stats_.setpoints_withheld;
      unsent_ = true;
      return DriverStatus::kNoData;
    }
    check_setpoint_rt(setpoint);
  }
  const bool fault = faulted();
  std::array<std::int32_t, kJoints> next = target_;
  if (!fault) {
    for (std::size_t j = 0; j < kJoints; ++j) {
      next[j] = to_counts(j, setpoint.position[j]);
    }
    if (static_cast<std::int64_t>(stats_.cycles) == config_.inject_jump_at_cycle) {
      next[0] += to_counts(0, config_.inject_jump_rad);  // fault injection: past every check
    }
    const double period_s = static_cast<double>(config_.period.count()) * 1e-9;
    for (std::size_t j = 0; j < kJoints; ++j) {
      // The velocity demand the drive will report once it took this target.
      const std::int32_t from = got_demand_[j] ? demand_[j] : target_[j];
      expected_vel_[j] = static_cast<double>(next[j] - from) / period_s;
    }
    target_ = next;
    unsent_ = false;
  }
  for (std::size_t j = 0; j < kJoints; ++j) {
    CanFrame f;
    f.id = kRpdo1Base + config_.node_ids[j];
    f.dlc = 6;
    // After a fault: quick stop with the target held; the drives brake on their own ramp.
    put_u16(f, 0, fault ? kCwQuickStop : kCwEnableOperation);
    put_u32(f, 2, static_cast<std::uint32_t>(target_[j]));
    if (!bus_.send_rt(f)) {
      // A link down is the bus's fault, not this node's; a refused send names the node.
      const bool down = bus_.link_down();
      raise_rt(down ? MasterFault::kBusOff : MasterFault::kSendFailed,
               down ? -1 : static_cast<int>(j));
    }
  }
  quick_stop_sent_ = quick_stop_sent_ || fault;
  return faulted() ? DriverStatus::kFault : DriverStatus::kOk;
}

void Cia402Master::check_setpoint_rt(const JointSetpoint& setpoint) noexcept {
  const double period_s = static_cast<double>(config_.period.count()) * 1e-9;
  for (std::size_t j = 0; j < kJoints; ++j) {
    const double q = setpoint.position[j];
    SetpointRejection why = SetpointRejection::kNone;
    if (!std::isfinite(q)) {
      why = SetpointRejection::kNotFinite;
    } else if (q < config_.position_min[j] || q > config_.position_max[j]) {
      why = SetpointRejection::kOutOfRange;
    } else {
      // From where the drive's setpoint generator is this period (the last target, or where
      // its missing-setpoint reaction took it); one count of rounding each side.
      const double from = to_rad(j, got_demand_[j] ? demand_[j] : target_[j]);
      const double count = to_rad(j, 1);
      if (std::abs(q - from) > config_.velocity_max[j] * period_s * (1.0 + 1e-6) + 2.0 * count) {
        why = SetpointRejection::kTooFast;
      }
    }
    if (why != SetpointRejection::kNone) {
      if (stats_.setpoints_rejected++ == 0) {
        stats_.rejection = why;
        stats_.rejected_joint = static_cast<int>(j);
        stats_.rejected_value = q;
      }
      // The last target stays (never a position made of this); quick stop goes out with it.
      raise_rt(MasterFault::kSetpointRejected, static_cast<int>(j));
      return;
    }
  }
}

std::string Cia402Master::fault_text() const {
  if (!faulted()) {
    return {};
  }
  std::ostringstream os;
  os << "CANopen fault at cycle " << stats_.fault_cycle << ": " << to_string(stats_.fault);
  if (stats_.fault_joint >= 0) {
    const auto j = static_cast<std::size_t>(stats_.fault_joint);
    const NodeStats& n = stats_.node[j];
    os << " on node " << int(config_.node_ids[j]) << " (joint " << j + 1 << ")";
    if (stats_.fault == MasterFault::kEmergency) {
      os << ": EMCY 0x" << std::hex << n.last_emcy_code << " (" << emcy_name(n.last_emcy_code)
         << "), error register 0x" << int(n.last_emcy_register) << std::dec;
    } else if (stats_.fault == MasterFault::kTpdoMissing) {
      os << ": " << stats_.fault_missed_in_a_row << " cycles in a row";
    } else if (stats_.fault == MasterFault::kDriveLeftOperation) {
      os << ": state '" << to_string(drive_state(n.statusword)) << "'";
    } else if (stats_.fault == MasterFault::kSetpointRejected) {
      os << ": " << to_string(stats_.rejection) << " (" << stats_.rejected_value
         << " rad), the last target held";
    }
  }
  os << "; quick stop sent to all drives";
  return os.str();
}

}  // namespace linetrack::drivers::canopen
