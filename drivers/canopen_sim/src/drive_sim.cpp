#include "linetrack/drivers/canopen/drive_sim.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace linetrack::drivers::canopen {

using can::CanFrame;

namespace {
constexpr std::uint32_t key(std::uint16_t index, std::uint8_t sub) {
  return (static_cast<std::uint32_t>(index) << 8) | sub;
}
}  // namespace

struct DriveSimulator::Node {
  struct Entry {
    std::uint32_t value = 0;
    std::uint8_t size = 4;
    bool read_only = false;
  };
  std::uint8_t id = 0;
  std::size_t joint = 0;
  double counts_per_rad = 1.0;
  NmtState nmt = NmtState::kBootUp;
  DriveState drive = DriveState::kSwitchOnDisabled;
  std::map<std::uint32_t, Entry> od;
  double position = 0.0;            ///< the arm's joint position after the last period (rad)
  std::int32_t latched_target = 0;  ///< from the last RPDO, taken at the next period
  bool have_rpdo = false;
  /// A setpoint came (RPDO, or the target at enable) that no period has taken yet.
  bool fresh = false;
  std::chrono::nanoseconds rpdo_stamp{0};  ///< its kernel receive stamp (0: unknown)
  std::uint32_t missing = 0;               ///< periods in a row without a fresh setpoint
  bool following = false;                  ///< this period follows the master (statusword bit 12)
  double hold_rad = 0.0;
  double qs_velocity = 0.0;
  double last_setpoint = 0.0;  ///< the setpoint generator: this period's position demand
  double last_velocity = 0.0;  ///< and its velocity demand
  bool checked = false;
  bool fault_ramp = false;  ///< in fault after operation: ramping down, then holding
  std::chrono::nanoseconds next_heartbeat{0};
  std::vector<std::uint32_t> sdo_log;

  double dyn_period = 0.02;  ///< the interpolation period this node runs

  [[nodiscard]] double interpolation_period() const {
    const double v = static_cast<double>(od.at(key(kInterpolationPeriod, 1)).value);
    const auto e = static_cast<std::int8_t>(od.at(key(kInterpolationPeriod, 2)).value & 0xFF);
    return v > 0.0 ? v * std::pow(10.0, e) : 0.02;
  }

  void reset_od() {
    od.clear();
    od[key(kHeartbeatProducer, 0)] = {0, 2, false};
    od[key(kSyncWindowLength, 0)] = {0, 4, false};  // 0: no window (CiA 301's default)
    od[key(kModesOfOperation, 0)] = {0, 1, false};
    od[key(kInterpolationPeriod, 1)] = {0, 1, false};
    od[key(kInterpolationPeriod, 2)] = {0, 1, false};
    od[key(0x1400, 1)] = {0x80000000U | (kRpdo1Base + id), 4, false};
    od[key(0x1400, 2)] = {0xFF, 1, false};
    od[key(0x1600, 0)] = {0, 1, false};
    od[key(0x1600, 1)] = {0, 4, false};
    od[key(0x1600, 2)] = {0, 4, false};
    od[key(0x1800, 1)] = {0x80000000U | (kTpdo1Base + id), 4, false};
    od[key(0x1800, 2)] = {0xFF, 1, false};
    od[key(0x1A00, 0)] = {0, 1, false};
    od[key(0x1A00, 1)] = {0, 4, false};
    od[key(0x1A00, 2)] = {0, 4, false};
    od[key(0x1801, 1)] = {0x80000000U | (kTpdo2Base + id), 4, false};
    od[key(0x1801, 2)] = {0xFF, 1, false};
    od[key(0x1A01, 0)] = {0, 1, false};
    od[key(0x1A01, 1)] = {0, 4, false};
    od[key(0x1A01, 2)] = {0, 4, false};
    // Reactions, at the defaults of a drive out of the box: quick stop to "switch on disabled"
    // (the master sets 6: this simulator implements only that), no extrapolation.
    od[key(kQuickStopOption, 0)] = {2, 2, false};
    od[key(kFaultReactionOption, 0)] = {2, 2, false};
    od[key(kQuickStopDecel, 0)] = {
        static_cast<std::uint32_t>(std::llround(default_decel_rad_s2 * counts_per_rad)), 4, false};
    od[key(kSetpointLossExtrapolation, 0)] = {0, 1, false};
    od[key(kPositionDemand, 0)] = {0, 4, true};
    od[key(kVelocityDemand, 0)] = {0, 4, true};
    od[key(kControlword, 0)] = {0, 2, false};
    od[key(kStatusword, 0)] = {0, 2, true};
    od[key(kPositionActual, 0)] = {0, 4, true};
    od[key(kTargetPosition, 0)] = {0, 4, false};
  }
  [[nodiscard]] std::int32_t actual_counts() const {
    return static_cast<std::int32_t>(std::llround(position * counts_per_rad));
  }
  [[nodiscard]] double decel_rad_s2() const {
    return static_cast<double>(od.at(key(kQuickStopDecel, 0)).value) / counts_per_rad;
  }
  [[nodiscard]] std::uint32_t extrapolation_periods() const {
    return od.at(key(kSetpointLossExtrapolation, 0)).value;
  }
  [[nodiscard]] bool tpdo_on(std::uint16_t comm, std::uint16_t map, std::uint32_t entries) const {
    return (od.at(key(comm, 1)).value & 0x80000000U) == 0 && od.at(key(map, 0)).value == entries;
  }
  double default_decel_rad_s2 = 8.0;
  void controlword(std::uint16_t cw) {
    od[key(kControlword, 0)].value = cw;
    if (drive == DriveState::kFault) {
      if ((cw & kCwFaultReset) != 0) {
        drive = DriveState::kSwitchOnDisabled;
        fault_ramp = false;
      }
      return;
    }
    const bool ev = (cw & 0x0002) != 0;  // enable voltage
    const bool qs = (cw & 0x0004) != 0;  // quick stop (low active)
    const bool so = (cw & 0x0001) != 0;  // switch on
    const bool eo = (cw & 0x0008) != 0;  // enable operation
    if (!ev) {
      drive = DriveState::kSwitchOnDisabled;
      return;
    }
    if (!qs) {
      if (drive == DriveState::kOperationEnabled) {
        // The ramp starts from the demand (the last setpoint and its rate), as a drive's
        // profile generator does: starting from the actual position would jump the setpoint.
        drive = DriveState::kQuickStopActive;
        qs_velocity = last_velocity;
        hold_rad = last_setpoint;
      } else if (drive != DriveState::kQuickStopActive) {
        drive = DriveState::kSwitchOnDisabled;
      }
      return;
    }
    if (drive == DriveState::kQuickStopActive) {
      return;  // leaves only by disable voltage (or enable operation, not supported here)
    }
    if (!so) {
      drive = DriveState::kReadyToSwitchOn;  // shutdown
    } else if (!eo) {
      if (drive == DriveState::kReadyToSwitchOn || drive == DriveState::kOperationEnabled) {
        drive = DriveState::kSwitchedOn;
      }
    } else if (drive == DriveState::kSwitchedOn || drive == DriveState::kOperationEnabled ||
               drive == DriveState::kReadyToSwitchOn) {
      if (drive != DriveState::kOperationEnabled) {
        latched_target = static_cast<std::int32_t>(od[key(kTargetPosition, 0)].value);
        have_rpdo = true;
        fresh = true;
        rpdo_stamp = std::chrono::nanoseconds(0);
        missing = 0;
      }
      drive = DriveState::kOperationEnabled;
    }
  }
};

DriveSimulator::DriveSimulator(can::CanBus& bus, const DriveSimConfig& config,
                               const can::Clock* clock)
    : bus_(bus), config_(config), clock_(clock) {
  // The period comes from 0x60C2 once configured; 20 ms until then (the drives are idle). A
  // synchronous RPDO is taken at the next SYNC: one of the arm's dead time cycles is that
  // transport.
  arm_ = sim::make_arm(config_.arm_model, config_.dynamics, config_.mujoco, arm_period_,
                       config_.substeps, 1);
  for (std::size_t j = 0; j < kJoints; ++j) {
    staged_[static_cast<Eigen::Index>(j)] = config_.initial_rad[j];
  }
  arm_->reset(staged_);
  for (std::size_t j = 0; j < kJoints; ++j) {
    auto n = std::make_unique<Node>();
    n->id = config_.node_ids[j];
    n->joint = j;
    n->counts_per_rad =
        config_.counts_per_rev[j] * config_.gear_ratio[j] / (2.0 * std::numbers::pi);
    n->default_decel_rad_s2 = config_.quick_stop_decel_rad_s2;
    n->position = config_.initial_rad[j];
    n->hold_rad = config_.initial_rad[j];
    n->reset_od();
    nodes_.push_back(std::move(n));
  }
}

DriveSimulator::~DriveSimulator() = default;

std::chrono::nanoseconds DriveSimulator::sync_window() const {
  return nodes_.empty()
             ? std::chrono::nanoseconds(0)
             : std::chrono::microseconds(nodes_.front()->od.at(key(kSyncWindowLength, 0)).value);
}

DriveState DriveSimulator::state(std::size_t j) const { return nodes_.at(j)->drive; }
NmtState DriveSimulator::nmt(std::size_t j) const { return nodes_.at(j)->nmt; }
double DriveSimulator::position_rad(std::size_t j) const {
  return arm_->position()[static_cast<Eigen::Index>(nodes_.at(j)->joint)];
}
double DriveSimulator::velocity_rad_s(std::size_t j) const {
  return arm_->velocity()[static_cast<Eigen::Index>(nodes_.at(j)->joint)];
}

void DriveSimulator::adopt_period(Node& n) {
  const double p = n.interpolation_period();
  n.dyn_period = p;
  if (std::abs(p - arm_period_) > 1e-9) {
    // One arm for the six drives: rebuilt at its pose (the drives start at rest).
    const control::JointVector q = arm_->position();
    arm_ =
        sim::make_arm(config_.arm_model, config_.dynamics, config_.mujoco, p, config_.substeps, 1);
    arm_->reset(q);
    staged_ = q;
    arm_period_ = p;
  }
}

void DriveSimulator::step_arm() {
  arm_->command(staged_);
  arm_->begin_cycle();
  for (std::size_t s = 0; s < config_.substeps; ++s) {
    arm_->substep();
  }
  const control::JointVector q = arm_->position();
  for (auto& n : nodes_) {
    n->position = q[static_cast<Eigen::Index>(n->joint)];
  }
}
const std::vector<std::uint32_t>& DriveSimulator::sdo_log(std::size_t j) const {
  return nodes_.at(j)->sdo_log;
}

void DriveSimulator::poll(std::chrono::nanoseconds now) {
  if (last_sync_.count() > 0 && !nodes_.empty()) {
    const double period_ns = nodes_.front()->dyn_period * 1e9;
    const auto watch =
        std::max(kSyncWatchMin, std::chrono::nanoseconds(static_cast<std::int64_t>(
                                    static_cast<double>(kSyncWatchPeriods) * period_ns)));
    if (now - last_sync_ > watch) {
      // The same periods the next SYNC would catch up (see handle()), run as they fall due.
      const double gap = static_cast<double>((now - last_sync_).count()) / period_ns;
      const auto due = static_cast<std::int64_t>(std::floor(gap - 0.95));
      while (own_periods_ < due) {
        ++own_periods_;
        ++watched_periods_;
        advance_held(last_sync_ + std::chrono::nanoseconds(static_cast<std::int64_t>(
                                      (static_cast<double>(own_periods_) + 0.95) * period_ns)));
      }
    }
  }
  for (auto& n : nodes_) {
    const std::uint32_t ms = n->od[key(kHeartbeatProducer, 0)].value;
    if (ms == 0 || n->nmt == NmtState::kBootUp ||
        syncs_ >= faults_[n->joint].heartbeat_off_from_sync) {
      continue;
    }
    if (now >= n->next_heartbeat) {
      (void)bus_.send_rt(heartbeat_frame(n->id, n->nmt));
      n->next_heartbeat = now + std::chrono::milliseconds(ms);
    }
  }
}

double DriveSimulator::period_setpoint(Node& n, std::chrono::nanoseconds start) {
  const double t = n.dyn_period;
  n.following = false;
  if (n.drive == DriveState::kOperationEnabled && n.have_rpdo) {
    // A setpoint that came before this period began is this period's (CiA 301: a synchronous
    // RPDO is actuated at the next SYNC; without SYNC at the drive's own period start).
    if (n.fresh && (start.count() == 0 || n.rpdo_stamp.count() == 0 || n.rpdo_stamp < start)) {
      n.fresh = false;
      n.missing = 0;
      n.following = true;
      n.hold_rad = n.position;
      return static_cast<double>(n.latched_target) / n.counts_per_rad;
    }
    // The missing-setpoint reaction (docs/target.md): extrapolate with the last velocity for
    // 0x2070 periods, then brake on the quick-stop deceleration 0x6085 to rest. Never a hold
    // of a moving target.
    ++n.missing;
    ++missing_setpoints_;
    if (n.missing <= n.extrapolation_periods()) {
      ++extrapolated_;
      return n.last_setpoint + n.last_velocity * t;
    }
    const double dv = n.decel_rad_s2() * t;
    const double v = std::abs(n.last_velocity) <= dv
                         ? 0.0
                         : n.last_velocity - std::copysign(dv, n.last_velocity);
    braked_ += n.last_velocity != 0.0 ? 1 : 0;
    return n.last_setpoint + v * t;
  }
  if (n.drive == DriveState::kQuickStopActive || (n.drive == DriveState::kFault && n.fault_ramp)) {
    const double dv = n.decel_rad_s2() * t;
    n.qs_velocity =
        std::abs(n.qs_velocity) <= dv ? 0.0 : n.qs_velocity - std::copysign(dv, n.qs_velocity);
    n.hold_rad += n.qs_velocity * t;
    return n.hold_rad;
  }
  if (n.drive != DriveState::kOperationEnabled) {
    n.hold_rad = n.position;
    n.checked = false;  // not powered: the motor follows nothing, nothing to check
  }
  return n.hold_rad;
}

void DriveSimulator::advance_held(std::chrono::nanoseconds start) {
  for (auto& np : nodes_) {
    Node& n = *np;
    if (n.nmt != NmtState::kOperational) {
      continue;
    }
    const double setpoint = period_setpoint(n, start);
    follow(n.joint, setpoint, n.following);
  }
  step_arm();
  ++held_periods_;
}

void DriveSimulator::on_sync(std::chrono::nanoseconds stamp) {
  // Handled after the window of this SYNC (the simulator's process was late): the periods run,
  // the reports are not sent (CiA 301), so no report can pass for a later SYNC's.
  const std::chrono::nanoseconds window = sync_window();
  auto past_window = [&] {
    return window.count() > 0 && clock_ != nullptr && stamp.count() > 0 &&
           clock_->now() - stamp > window;
  };
  const bool expired = past_window();
  for (auto& np : nodes_) {
    Node& n = *np;
    if (n.nmt != NmtState::kOperational) {
      continue;
    }
    const DriveFaults& f = faults_[n.joint];
    const bool was_enabled =
        n.drive == DriveState::kOperationEnabled || n.drive == DriveState::kQuickStopActive;
    if (syncs_ == f.emcy_at_sync) {
      (void)bus_.send_rt(emcy_frame(n.id, f.emcy_code, 0x03));
      n.drive = DriveState::kFault;
    }
    if (syncs_ == f.fault_at_sync) {
      n.drive = DriveState::kFault;
    }
    if (was_enabled && n.drive == DriveState::kFault) {
      // Fault reaction "slow down on the quick-stop ramp" (0x605E = 2), then hold.
      n.qs_velocity = n.last_velocity;
      n.hold_rad = n.last_setpoint;
      n.fault_ramp = true;
    }
    // This period's setpoint (the latched target, the missing-setpoint reaction, the
    // quick-stop ramp, or hold), then the TPDOs: the actual position sampled at SYNC, and the
    // setpoint generator's state for this period.
    const std::int32_t actual = n.actual_counts();
    const double setpoint = period_setpoint(n, stamp);
    const double velocity = n.checked ? (setpoint - n.last_setpoint) / n.dyn_period : 0.0;
    const bool dropped = expired || (syncs_ >= f.drop_tpdo_from_sync &&
                                     syncs_ < f.drop_tpdo_from_sync + f.drop_tpdo_count);
    tpdo_window_expired_ += expired ? 1 : 0;
    const std::uint16_t sw =
        static_cast<std::uint16_t>(statusword_of(n.drive) | (n.following ? kSwFollowsCommand : 0));
    n.od[key(kStatusword, 0)].value = sw;
    if (n.tpdo_on(0x1800, 0x1A00, 2) && !dropped) {
      CanFrame t;
      t.id = n.od[key(0x1800, 1)].value & 0x7FF;
      t.dlc = 6;
      put_u16(t, 0, sw);
      put_u32(t, 2, static_cast<std::uint32_t>(actual));
      (void)bus_.send_rt(t);
    }
    if (n.tpdo_on(0x1801, 0x1A01, 2) && !dropped) {
      CanFrame t;
      t.id = n.od[key(0x1801, 1)].value & 0x7FF;
      t.dlc = 8;
      put_u32(t, 0, static_cast<std::uint32_t>(std::llround(setpoint * n.counts_per_rad)));
      put_u32(t, 4, static_cast<std::uint32_t>(std::llround(velocity * n.counts_per_rad)));
      (void)bus_.send_rt(t);
      // The check and the send are not one step: a stall between them puts a report out late.
      tpdo_sent_late_ += past_window() ? 1 : 0;
    }
    follow(n.joint, setpoint, n.following);
  }
  step_arm();
  ++syncs_;
}

void DriveSimulator::follow(std::size_t joint, double setpoint, bool from_master) {
  Node& n = *nodes_.at(joint);
  const double t = n.dyn_period;
  const double v = (setpoint - n.last_setpoint) / t;
  if (n.checked) {
    const double vmax = config_.velocity_max[joint];
    const double amax = config_.acceleration_max[joint];
    const bool bad_v = vmax > 0.0 && std::abs(v) > vmax * (1.0 + 1e-6);
    const bool bad_a = amax > 0.0 && std::abs(v - n.last_velocity) / t > amax * (1.0 + 1e-6);
    if (bad_v || bad_a) {
      // The master's setpoints and the drive's own reactions are counted apart: the first is a
      // product fault, the second a reaction that breaks the limits it was defined within.
      ++(from_master ? violations_ : reaction_violations_);
      if (violation_log_.size() < 4) {
        violation_log_.push_back(
            "node " + std::to_string(n.id) + " SYNC " + std::to_string(syncs_) + " (" +
            std::to_string(held_periods_) + " periods without SYNC so far) " +
            (from_master ? "master's setpoint" : "own reaction") + " v " + std::to_string(v) +
            " rad/s, a " + std::to_string((v - n.last_velocity) / t) + " rad/s^2, state " +
            to_string(n.drive));
      }
    }
  }
  // The first period after power-up starts from rest (the setpoint before it is unknown).
  n.last_velocity = n.checked ? v : 0.0;
  n.checked = true;
  n.last_setpoint = setpoint;
  n.od[key(kPositionDemand, 0)].value =
      static_cast<std::uint32_t>(std::llround(setpoint * n.counts_per_rad));
  n.od[key(kVelocityDemand, 0)].value =
      static_cast<std::uint32_t>(std::llround(n.last_velocity * n.counts_per_rad));
  staged_[static_cast<Eigen::Index>(joint)] = setpoint;  // the arm steps once all nodes took theirs
}

void DriveSimulator::handle(const CanFrame& f) {
  if (f.error) {
    return;
  }
  if (f.id == kNmt && f.dlc == 2) {
    for (auto& n : nodes_) {
      if (f.data[1] != 0 && f.data[1] != n->id) {
        continue;
      }
      switch (static_cast<NmtCommand>(f.data[0])) {
        case NmtCommand::kStart:
          n->nmt = NmtState::kOperational;
          adopt_period(*n);
          break;
        case NmtCommand::kStop:
          n->nmt = NmtState::kStopped;
          break;
        case NmtCommand::kPreOperational:
          n->nmt = NmtState::kPreOperational;
          break;
        case NmtCommand::kResetNode:
        case NmtCommand::kResetCommunication: {
          const double q = n->position;
          const DriveState d = n->drive;
          n->reset_od();
          n->drive = d == DriveState::kFault ? DriveState::kFault : DriveState::kSwitchOnDisabled;
          n->have_rpdo = false;
          n->fresh = false;
          n->missing = 0;
          n->hold_rad = q;
          n->sdo_log.clear();
          (void)bus_.send_rt(heartbeat_frame(n->id, NmtState::kBootUp));
          n->nmt = NmtState::kPreOperational;
          break;
        }
      }
    }
    return;
  }
  if (f.id == kSync) {
    // The drives lock their cycle to SYNC. Each SYNC restarts a drive's own period timer; when
    // it runs out (one period plus 95 % tolerance) with no SYNC, the drive runs a period on its
    // own, holding the last target (the master skipped a slot). A SYNC that is merely late
    // (wake-up latency) never adds periods.
    if (f.stamp.count() > 0 && !nodes_.empty()) {
      const double period_ns = nodes_.front()->dyn_period * 1e9;
      if (last_sync_.count() > 0) {
        const double gap = static_cast<double>((f.stamp - last_sync_).count()) / period_ns;
        auto missing = static_cast<std::int64_t>(std::floor(gap - 0.95));
        missing = std::min<std::int64_t>(missing, std::max<std::int64_t>(50, own_periods_));
        // The SYNC watch (poll()) may have run the first of them already.
        for (std::int64_t i = own_periods_ + 1; i <= missing; ++i) {
          // The i-th period on the drive's own timer began when it gave up waiting for SYNC.
          advance_held(last_sync_ + std::chrono::nanoseconds(static_cast<std::int64_t>(
                                        (static_cast<double>(i) + 0.95) * period_ns)));
        }
      }
      last_sync_ = f.stamp;
      own_periods_ = 0;
    }
    on_sync(f.stamp);
    return;
  }
  for (auto& np : nodes_) {
    Node& n = *np;
    if (f.id == (n.od[key(0x1400, 1)].value & 0x7FF) &&
        (n.od[key(0x1400, 1)].value & 0x80000000U) == 0) {
      if (n.nmt != NmtState::kOperational || f.dlc != 6) {
        return;
      }
      const std::chrono::nanoseconds window = sync_window();
      if (window.count() > 0 && last_sync_.count() > 0 && f.stamp.count() > 0 &&
          f.stamp - last_sync_ > window) {
        // Outside the window of the last SYNC (CiA 301): discarded, the controlword with it. The
        // master computed it for a period that has begun on the drive's own timer.
        ++rpdo_discarded_;
        return;
      }
      n.controlword(get_u16(f, 0));
      n.latched_target = static_cast<std::int32_t>(get_u32(f, 2));
      n.od[key(kTargetPosition, 0)].value = static_cast<std::uint32_t>(n.latched_target);
      n.have_rpdo = true;
      n.fresh = true;
      n.rpdo_stamp = f.stamp;
      return;
    }
    if (f.id != kSdoRxBase + n.id || f.dlc != 8 || n.nmt == NmtState::kStopped) {
      continue;
    }
    const std::uint16_t index = get_u16(f, 1);
    const std::uint8_t sub = f.data[3];
    n.sdo_log.push_back(key(index, sub));
    CanFrame r;
    r.id = kSdoTxBase + n.id;
    r.dlc = 8;
    put_u16(r, 1, index);
    r.data[3] = sub;
    auto abort = [&](std::uint32_t code) {
      r.data[0] = 0x80;
      put_u32(r, 4, code);
      (void)bus_.send_rt(r);
    };
    const auto it = n.od.find(key(index, sub));
    if (it == n.od.end()) {
      const bool index_known = n.od.lower_bound(key(index, 0)) != n.od.end() &&
                               (n.od.lower_bound(key(index, 0))->first >> 8) == index;
      abort(index_known ? 0x06090011 : 0x06020000);
      return;
    }
    const std::uint8_t cs = f.data[0];
    if ((cs & 0xE0) == 0x20) {  // download
      if ((cs & 0x02) == 0) {
        abort(0x05040001);  // segmented: not supported
        return;
      }
      const std::uint8_t size =
          (cs & 0x01) != 0 ? static_cast<std::uint8_t>(4 - ((cs >> 2) & 3)) : 4;
      if (it->second.read_only) {
        abort(0x06010002);
        return;
      }
      if (size != it->second.size) {
        abort(0x06070010);
        return;
      }
      std::uint32_t v = get_u32(f, 4);
      if (size < 4) {
        v &= (1U << (8 * size)) - 1;
      }
      if (index == kModesOfOperation &&
          (static_cast<std::int8_t>(v) != kModeCsp || faults_[n.joint].reject_mode)) {
        abort(0x06090030);
        return;
      }
      // The reactions this simulator implements; anything else is refused, not ignored.
      if ((index == kQuickStopOption && static_cast<std::int16_t>(v) != kQuickStopRampStay) ||
          (index == kFaultReactionOption &&
           static_cast<std::int16_t>(v) != kFaultReactionQuickStopRamp) ||
          (index == kQuickStopDecel && v == 0)) {
        abort(0x06090030);
        return;
      }
      it->second.value = v;
      if (index == kControlword) {
        n.controlword(static_cast<std::uint16_t>(v));
      }
      r.data[0] = 0x60;
      (void)bus_.send_rt(r);
      return;
    }
    if (cs == 0x40) {  // upload
      std::uint32_t v = it->second.value;
      if (index == kStatusword) {
        v = statusword_of(n.drive);
      } else if (index == kPositionActual) {
        v = static_cast<std::uint32_t>(n.actual_counts());
      }
      r.data[0] = static_cast<std::uint8_t>(0x43 | ((4 - it->second.size) << 2));
      put_u32(r, 4, v);
      (void)bus_.send_rt(r);
      return;
    }
    abort(0x05040001);
    return;
  }
}

}  // namespace linetrack::drivers::canopen
