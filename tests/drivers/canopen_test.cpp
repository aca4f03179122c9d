// The CiA 402 master against the drive simulator over an in-process CAN bus (the same protocol
// code runs over vcan0 in the emulated target): start-up, the cycle's frame pattern, faults.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <deque>
#include <limits>
#include <numbers>

#include "linetrack/drivers/canopen/cia402_master.hpp"
#include "linetrack/drivers/canopen/drive_sim.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::drivers::canopen {
namespace {

using can::CanFrame;
using ::testing::HasSubstr;

class ManualClock final : public can::Clock {
 public:
  [[nodiscard]] std::chrono::nanoseconds now() const noexcept override { return t; }
  std::chrono::nanoseconds t{1'000'000'000};
};

// Two endpoints on one bus: what the master sends reaches the simulator at once (its replies
// queue up for the master); every frame is logged in bus order, like a capture.
// The master's frames carry the receive stamp a kernel would give them (the test clock), so
// the simulator's own period timer runs.
struct Bus {
  struct Master final : can::CanBus {
    Bus* bus = nullptr;
    bool send_rt(const CanFrame& f_in) noexcept override {
      if (bus->down) {
        return false;
      }
      if (f_in.id == kSync && bus->clock != nullptr) {
        bus->clock->t += bus->preempt_before_sync;  // the loop preempted just before its send
      }
      if (f_in.id > kRpdo1Base && f_in.id <= kRpdo1Base + 127 && bus->clock != nullptr) {
        bus->clock->t += bus->preempt_before_rpdo;  // preempted between its checks and the send
        bus->preempt_before_rpdo = std::chrono::nanoseconds(0);
      }
      CanFrame f = f_in;
      f.stamp = bus->clock != nullptr ? bus->clock->t : std::chrono::nanoseconds(0);
      bus->log.push_back(f);
      if (bus->sim == nullptr) {
        return true;
      }
      if (bus->drive_stalled) {
        bus->to_sim.push_back(f);  // the drives' process stalled: its frames wait in the socket
        return true;
      }
      // The drives' process runs again: it works through what waited, in bus order, late.
      while (!bus->to_sim.empty()) {
        bus->sim->handle(bus->to_sim.front());
        bus->to_sim.pop_front();
      }
      bus->sim->handle(f);
      return true;
    }
    bool receive_rt(CanFrame& f, std::chrono::nanoseconds) noexcept override {
      if (bus->to_master.empty()) {
        return false;
      }
      f = bus->to_master.front();
      bus->to_master.pop_front();
      return true;
    }
    [[nodiscard]] bool link_down() const noexcept override { return bus->down; }
  };
  struct Sim final : can::CanBus {
    Bus* bus = nullptr;
    bool send_rt(const CanFrame& f_in) noexcept override {
      CanFrame f = f_in;  // the master's kernel stamps it on arrival: now
      f.stamp = bus->clock != nullptr ? bus->clock->t : std::chrono::nanoseconds(0);
      bus->log.push_back(f);
      bus->to_master.push_back(f);
      return true;
    }
    bool receive_rt(CanFrame&, std::chrono::nanoseconds) noexcept override { return false; }
    [[nodiscard]] bool link_down() const noexcept override { return false; }
  };
  Bus() {
    master.bus = this;
    sim_end.bus = this;
  }
  Master master;
  Sim sim_end;
  DriveSimulator* sim = nullptr;
  ManualClock* clock = nullptr;
  std::chrono::nanoseconds preempt_before_sync{0};
  std::chrono::nanoseconds preempt_before_rpdo{0};  // once, before the next RPDO
  bool drive_stalled = false;
  std::deque<CanFrame> to_sim;
  std::deque<CanFrame> to_master;
  std::vector<CanFrame> log;
  bool down = false;
};

constexpr double kCounts = 1048576.0;

struct Rig {
  /// @p arm: the rigid-body arm behind the drives (null: six linear joints).
  explicit Rig(const sim::MujocoArmConfig* arm = nullptr) {
    DriveSimConfig dc;
    if (arm != nullptr) {
      dc.arm_model = sim::ArmModel::kMujoco;
      dc.mujoco = *arm;
    }
    for (std::size_t j = 0; j < kJoints; ++j) {
      dc.counts_per_rev[j] = kCounts;
      dc.gear_ratio[j] = 1.0;
      dc.dynamics[j] = sim::JointDynamicsConfig{2, 5.0, 0.8};
      dc.initial_rad[j] = 0.1 * static_cast<double>(j) - 0.2;
      dc.velocity_max[j] = 2.0;
      dc.acceleration_max[j] = 12.0;
    }
    sim = std::make_unique<DriveSimulator>(bus.sim_end, dc, &clock);
    bus.sim = sim.get();
    bus.clock = &clock;
    mc.period = std::chrono::milliseconds(4);
    for (std::size_t j = 0; j < kJoints; ++j) {
      mc.counts_per_rev[j] = kCounts;
      mc.gear_ratio[j] = 1.0;
    }
    mc.missed_tpdo_limit = 3;
    for (std::size_t j = 0; j < kJoints; ++j) {
      mc.position_min[j] = -3.0;
      mc.position_max[j] = 3.0;
      mc.velocity_max[j] = 2.0;
    }
    master = std::make_unique<Cia402Master>(bus.master, clock, mc);
  }
  // One cycle as the loop runs it: heartbeats due, read, then a setpoint.
  DriverStatus cycle(const JointArray& q, JointSample* out = nullptr) {
    sim->poll(clock.t);
    JointSample s;
    const DriverStatus st = master->read_joints_rt(s);
    JointSetpoint sp;
    sp.position = q;
    (void)master->send_setpoint_rt(sp);
    clock.t += mc.period;
    if (out != nullptr) {
      *out = s;
    }
    return st;
  }
  // One cycle whose setpoint is computed from this cycle's sample, as the loop does.
  template <typename F>
  DriverStatus cycle_with(F&& setpoint_of, JointSample* out = nullptr) {
    sim->poll(clock.t);
    JointSample s;
    const DriverStatus st = master->read_joints_rt(s);
    JointSetpoint sp;
    sp.position = setpoint_of(s);
    (void)master->send_setpoint_rt(sp);
    clock.t += mc.period;
    if (out != nullptr) {
      *out = s;
    }
    return st;
  }
  JointArray start_position() const {
    JointArray q{};
    for (std::size_t j = 0; j < kJoints; ++j) {
      q[j] = 0.1 * static_cast<double>(j) - 0.2;
    }
    return q;
  }
  Bus bus;
  ManualClock clock;
  MasterConfig mc;
  std::unique_ptr<DriveSimulator> sim;
  std::unique_ptr<Cia402Master> master;
};

constexpr std::uint32_t key(std::uint16_t index, std::uint8_t sub) {
  return (static_cast<std::uint32_t>(index) << 8) | sub;
}

TEST(Cia402Master, StartUpConfiguresEveryNodeAndEnablesAtTheActualPosition) {
  Rig r;
  r.master->start();
  const std::vector<std::uint32_t> config = {
      key(0x1017, 0), key(0x1007, 0), key(0x6060, 0), key(0x60C2, 1), key(0x60C2, 2),
      key(0x1400, 1), key(0x1600, 0), key(0x1600, 1), key(0x1600, 2), key(0x1600, 0),
      key(0x1400, 2), key(0x1400, 1), key(0x1800, 1), key(0x1A00, 0), key(0x1A00, 1),
      key(0x1A00, 2), key(0x1A00, 0), key(0x1800, 2), key(0x1800, 1), key(0x1801, 1),
      key(0x1A01, 0), key(0x1A01, 1), key(0x1A01, 2), key(0x1A01, 0), key(0x1801, 2),
      key(0x1801, 1), key(0x605A, 0), key(0x605E, 0), key(0x6085, 0), key(0x2070, 0),
      key(0x6041, 0), key(0x6064, 0), key(0x607A, 0), key(0x6040, 0), key(0x6041, 0),
      key(0x6040, 0), key(0x6041, 0), key(0x6040, 0), key(0x6041, 0)};
  for (std::size_t j = 0; j < kJoints; ++j) {
    EXPECT_EQ(r.sim->state(j), DriveState::kOperationEnabled) << "joint " << j;
    EXPECT_EQ(r.sim->nmt(j), NmtState::kOperational);
    EXPECT_EQ(r.sim->sdo_log(j), config) << "joint " << j;
  }
  // The synchronous window: 0.8 of the 4 ms period, in us, to every node.
  int windows = 0;
  for (const CanFrame& f : r.bus.log) {
    if (f.id > kSdoRxBase && f.id <= kSdoRxBase + 6 && f.data[1] == 0x07 && f.data[2] == 0x10) {
      EXPECT_EQ(f.data[0], 0x23);  // expedited download, 4 bytes
      EXPECT_EQ(f.data[4] | (f.data[5] << 8) | (f.data[6] << 16) | (f.data[7] << 24), 3200);
      ++windows;
    }
  }
  EXPECT_EQ(windows, 6);
  // The first cycles hold the start pose: nothing jumps.
  for (int k = 0; k < 50; ++k) {
    JointSample s;
    ASSERT_EQ(r.cycle(r.start_position(), &s), DriverStatus::kOk) << k;
    for (std::size_t j = 0; j < kJoints; ++j) {
      EXPECT_NEAR(s.position[j], r.start_position()[j], 2.0 * std::numbers::pi / kCounts);
    }
  }
}

// Per cycle on the bus: one SYNC, then each node's two TPDOs, then the six RPDOs, before the
// next SYNC; and the drives follow the commanded trajectory.
TEST(Cia402Master, EachCycleIsSyncTwelveTpdosSixRpdosAndTheDrivesFollow) {
  Rig r;
  r.master->start();
  const std::size_t first = r.bus.log.size();
  const JointArray q0 = r.start_position();
  double worst = 0.0;
  for (int k = 0; k < 500; ++k) {
    JointArray q = q0;
    const double t = 0.004 * k;
    for (std::size_t j = 0; j < kJoints; ++j) {
      q[j] += 0.05 * (1.0 - std::cos(2.0 * std::numbers::pi * 0.5 * t));
    }
    JointSample s;
    ASSERT_EQ(r.cycle(q, &s), DriverStatus::kOk) << k;
    if (k > 100) {
      worst = std::max(worst, std::abs(s.position[2] - q[2]));
    }
  }
  EXPECT_LT(worst, 0.01);  // a lagging but following drive
  EXPECT_GT(worst, 1e-5);  // and not a copy of the command
  std::size_t i = first;
  int cycles = 0;
  while (i < r.bus.log.size()) {
    // Heartbeats may come anywhere; leave them out of the pattern.
    std::vector<std::uint32_t> ids;
    for (; i < r.bus.log.size(); ++i) {
      const std::uint32_t id = r.bus.log[i].id;
      if (id >= kHeartbeatBase && id < kHeartbeatBase + 0x80) {
        continue;
      }
      if (id == kSync && !ids.empty()) {
        break;
      }
      ids.push_back(id);
    }
    ASSERT_EQ(ids.size(), 19U) << "cycle " << cycles;
    EXPECT_EQ(ids[0], kSync);
    for (std::size_t n = 0; n < 6; ++n) {
      EXPECT_EQ(ids[1 + 2 * n], kTpdo1Base + 1 + n);
      EXPECT_EQ(ids[2 + 2 * n], kTpdo2Base + 1 + n);
      EXPECT_EQ(ids[13 + n], kRpdo1Base + 1 + n);
    }
    ++cycles;
  }
  EXPECT_EQ(cycles, 500);
  EXPECT_EQ(r.sim->setpoint_violations(), 0U);
  EXPECT_EQ(r.sim->missing_setpoints(), 0U);
  const MasterStats st = r.master->stats();
  EXPECT_EQ(st.drives_moved_on, 0U);
  for (const NodeStats& n : st.node) {
    EXPECT_EQ(n.tpdo_missed, 0U);
    EXPECT_EQ(n.tpdo_received, 500U);
    EXPECT_GT(n.heartbeats, 30U);
  }
  EXPECT_FALSE(r.master->faulted());
}

/// The servo of the shipped configuration's rigid-body arm.
sim::MujocoArmConfig shipped_arm() {
  return firmware::load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml",
                                   {"sim.robot.model=mujoco"})
      .sim.mujoco;
}

// Moves joint 2 alone (the shoulder, 0.3 rad in 1 s) and holds the other five at their start;
// returns the largest deviation of the held joints from their setpoints.
double held_joints_deviation(Rig& r) {
  r.master->start();
  const JointArray q0 = r.start_position();
  double worst = 0.0;
  for (int k = 0; k < 400; ++k) {
    JointArray q = q0;
    const double t = std::min(1.0, 0.004 * k);
    q[1] += 0.15 * (1.0 - std::cos(std::numbers::pi * t));
    JointSample s;
    EXPECT_EQ(r.cycle(q, &s), DriverStatus::kOk) << k;
    for (std::size_t j = 0; j < kJoints; ++j) {
      if (j != 1 && k > 10) {
        worst = std::max(worst, std::abs(s.position[j] - q0[j]));
      }
    }
  }
  EXPECT_EQ(r.sim->setpoint_violations(), 0U);
  return worst;
}

// The drive simulator with sim.robot.model mujoco: one rigid body behind the six drives, stepped
// once per period after all six took their setpoints. The shoulder's motion moves the arm's
// inertia and gravity under the other joints: their servos see it (a small deviation, then
// corrected), where six independent linear joints stay within an encoder count.
TEST(Cia402Master, TheSixDrivesMoveOneRigidBodyArm) {
  const sim::MujocoArmConfig arm = shipped_arm();
  Rig rigid(&arm);
  const double coupled = held_joints_deviation(rigid);
  Rig linear;
  const double independent = held_joints_deviation(linear);
  RecordProperty("held_joints_deviation_rad", std::to_string(coupled));
  // One encoder count is 6e-6 rad: the independent joints stay within it (quantisation only).
  EXPECT_LT(independent, 6.1e-6) << "coupled " << coupled;
  EXPECT_GT(coupled, 10.0 * 6e-6) << "independent " << independent;
  EXPECT_LT(coupled, 0.01);  // held by their servos all the same
  // And the moved joint follows on the rigid-body arm too.
  EXPECT_NEAR(rigid.sim->position_rad(1), rigid.start_position()[1] + 0.3, 0.01);
  EXPECT_FALSE(rigid.master->faulted());
}

// A loop preempted between taking the time and sending its SYNC (an emulator stall, seen in the
// target under stress-ng) must not shorten the drives' window: their TPDOs answer the SYNC when
// it was sent, and the deadline counts from then.
TEST(Cia402Master, ALoopPreemptedBeforeItsSyncStillGivesTheDrivesTheirWindow) {
  Rig r;
  r.master->start();
  const JointArray q = r.start_position();
  for (int k = 0; k < 10; ++k) {
    ASSERT_EQ(r.cycle(q), DriverStatus::kOk) << k;
  }
  // Preempted for 60 % of the period (the deadline is 50 %) before each SYNC goes out.
  r.bus.preempt_before_sync = r.mc.period * 6 / 10;
  for (int k = 0; k < 20; ++k) {
    EXPECT_EQ(r.cycle(q), DriverStatus::kOk) << k;
  }
  for (std::size_t j = 0; j < kJoints; ++j) {
    EXPECT_EQ(r.master->stats().node[j].tpdo_missed, 0U) << "node " << j + 1;
  }
  EXPECT_FALSE(r.master->faulted());
}

TEST(Cia402Master, OneMissedTpdoIsSurvivedThreeInARowStopTheRobotOnItsRamp) {
  Rig r;
  r.master->start();
  JointArray q = r.start_position();
  r.sim->faults(2).drop_tpdo_from_sync = 20;
  r.sim->faults(2).drop_tpdo_count = 1;
  for (int k = 0; k < 60; ++k) {
    const DriverStatus s = r.cycle(q);
    EXPECT_EQ(s, k == 20 ? DriverStatus::kNoData : DriverStatus::kOk) << k;
  }
  EXPECT_FALSE(r.master->faulted());
  EXPECT_EQ(r.master->stats().node[2].tpdo_missed, 1U);
  // Without node 3's setpoint state that cycle's setpoint is withheld (the drives' reaction
  // covers the period), the next continues from where they are.
  EXPECT_EQ(r.master->stats().setpoints_withheld, 1U);
  EXPECT_EQ(r.sim->setpoint_violations(), 0U);  // start-up and the survived TPDO included
  // Moving at speed (reached at 10 rad/s^2), then node 3 goes silent for good.
  double speed = 0.0;
  for (int k = 0; k < 200; ++k) {
    speed = std::min(0.5, speed + 10.0 * 0.004);
    q[1] += 0.004 * speed;  // 0.5 rad/s on joint 2
    ASSERT_EQ(r.cycle(q), DriverStatus::kOk);
  }
  EXPECT_EQ(r.sim->setpoint_violations(), 0U);
  const double v_before = r.sim->velocity_rad_s(1);
  EXPECT_GT(v_before, 0.4);
  r.sim->faults(2).drop_tpdo_from_sync = r.sim->syncs();
  r.sim->faults(2).drop_tpdo_count = 1000;
  int faulted_at = -1;
  double last = r.sim->position_rad(1);
  double max_dv = 0.0;
  double prev_v = v_before;
  for (int k = 0; k < 300; ++k) {
    q[1] += 0.004 * 0.5;  // the loop keeps commanding: the master must not pass it on
    const DriverStatus s = r.cycle(q);
    if (s == DriverStatus::kFault && faulted_at < 0) {
      faulted_at = k;
    }
    const double v = (r.sim->position_rad(1) - last) / 0.004;
    max_dv = std::max(max_dv, std::abs(v - prev_v));
    prev_v = v;
    last = r.sim->position_rad(1);
  }
  EXPECT_EQ(faulted_at, 2);  // the third missed TPDO in a row
  const MasterStats st = r.master->stats();
  EXPECT_EQ(st.fault, MasterFault::kTpdoMissing);
  EXPECT_EQ(st.fault_joint, 2);
  EXPECT_THAT(r.master->fault_text(), HasSubstr("node 3"));
  for (std::size_t j = 0; j < kJoints; ++j) {
    EXPECT_EQ(r.sim->state(j), DriveState::kQuickStopActive) << j;
    EXPECT_NEAR(r.sim->velocity_rad_s(j), 0.0, 1e-3) << "stopped";
  }
  // Braked, no jump: the velocity changes by at most the quick-stop ramp (8 rad/s^2) plus the
  // drive's own dynamics per cycle.
  EXPECT_LT(max_dv, 8.0 * 0.004 * 3.0);
  // What the drives followed stayed inside the limits (the quick-stop ramp is 8 < 12 rad/s^2).
  EXPECT_EQ(r.sim->setpoint_violations(), 0U);
}

TEST(Cia402Master, AnEmergencyIsAFaultReportedByName) {
  Rig r;
  r.master->start();
  r.sim->faults(4).emcy_at_sync = 10;
  DriverStatus s = DriverStatus::kOk;
  for (int k = 0; k < 15; ++k) {
    s = r.cycle(r.start_position());
  }
  EXPECT_EQ(s, DriverStatus::kFault);
  EXPECT_EQ(r.master->stats().fault, MasterFault::kEmergency);
  EXPECT_THAT(r.master->fault_text(), HasSubstr("node 5"));
  EXPECT_THAT(r.master->fault_text(), HasSubstr("0x2310 (continuous over-current)"));
}

TEST(Cia402Master, HeartbeatLossIsAFault) {
  Rig r;
  r.master->start();
  r.sim->faults(5).heartbeat_off_from_sync = 25;
  int faulted_at = -1;
  for (int k = 0; k < 120 && faulted_at < 0; ++k) {
    if (r.cycle(r.start_position()) == DriverStatus::kFault) {
      faulted_at = k;
    }
  }
  ASSERT_GT(faulted_at, 25);
  // Within the consumer timeout (150 ms) plus one producer period (50 ms): 50 cycles of 4 ms.
  EXPECT_LE(faulted_at, 25 + 50 + 2);
  EXPECT_EQ(r.master->stats().fault, MasterFault::kHeartbeatLost);
  EXPECT_EQ(r.master->stats().fault_joint, 5);
}

TEST(Cia402Master, ALinkThatGoesDownIsBusOff) {
  Rig r;
  r.master->start();
  (void)r.cycle(r.start_position());
  r.bus.down = true;
  EXPECT_EQ(r.cycle(r.start_position()), DriverStatus::kFault);
  EXPECT_EQ(r.master->stats().fault, MasterFault::kBusOff);
  // An error frame from the controller is a fault too.
  Rig r2;
  r2.master->start();
  CanFrame err;
  err.error = true;
  err.id = 0x40;  // CAN_ERR_BUSOFF
  r2.bus.to_master.push_back(err);
  EXPECT_EQ(r2.cycle(r2.start_position()), DriverStatus::kFault);
  EXPECT_EQ(r2.master->stats().error_frames, 1U);
}

TEST(Cia402Master, BadFramesAreCountedNotFatal) {
  Rig r;
  r.master->start();
  CanFrame short_tpdo;
  short_tpdo.id = kTpdo1Base + 1;
  short_tpdo.dlc = 3;
  CanFrame foreign;
  foreign.id = 0x123;
  foreign.dlc = 8;
  CanFrame stray_sdo;
  stray_sdo.id = kSdoTxBase + 2;
  stray_sdo.dlc = 8;
  r.bus.to_master.push_back(short_tpdo);
  r.bus.to_master.push_back(foreign);
  r.bus.to_master.push_back(stray_sdo);
  EXPECT_EQ(r.cycle(r.start_position()), DriverStatus::kOk);
  EXPECT_EQ(r.master->stats().bad_frames, 3U);
  EXPECT_FALSE(r.master->faulted());
}

TEST(Cia402Master, StartUpErrorsNameTheNodeObjectAndAbortCode) {
  {
    Rig r;
    r.sim->faults(3).reject_mode = true;
    try {
      r.master->start();
      FAIL() << "started although node 4 refused CSP";
    } catch (const CanopenError& e) {
      EXPECT_THAT(e.what(), HasSubstr("node 4"));
      EXPECT_THAT(e.what(), HasSubstr("0x6060"));
      EXPECT_THAT(e.what(), HasSubstr("invalid value for parameter"));
    }
  }
  {
    Rig r;
    r.mc.node_ids[5] = 9;  // no such node on the bus
    r.master = std::make_unique<Cia402Master>(r.bus.master, r.clock, r.mc);
    try {
      r.master->start();
      FAIL() << "started without node 9";
    } catch (const CanopenError& e) {
      EXPECT_THAT(e.what(), HasSubstr("no boot-up"));
      EXPECT_THAT(e.what(), HasSubstr("9"));
    }
  }
}

// The last target RPDO sent to node @p node: controlword and target counts.
std::pair<std::uint16_t, std::int32_t> last_rpdo(const Bus& bus, std::uint8_t node) {
  for (auto it = bus.log.rbegin(); it != bus.log.rend(); ++it) {
    if (it->id == kRpdo1Base + node) {
      return {get_u16(*it, 0), static_cast<std::int32_t>(get_u32(*it, 2))};
    }
  }
  return {0, 0};
}

// Defence in depth: what the loop should never produce is never turned into a position.
TEST(Cia402Master, ANonFiniteOutOfRangeOrTooFastSetpointIsRefusedTheLastTargetHeld) {
  struct Case {
    const char* name;
    double value;
    SetpointRejection why;
  };
  for (const Case& c :
       {Case{"NaN", std::nan(""), SetpointRejection::kNotFinite},
        Case{"inf", std::numeric_limits<double>::infinity(), SetpointRejection::kNotFinite},
        Case{"out of range", 3.5, SetpointRejection::kOutOfRange},
        Case{"huge jump", 0.5, SetpointRejection::kTooFast}}) {
    SCOPED_TRACE(c.name);
    Rig r;
    r.master->start();
    // Moving at 0.5 rad/s on joint 3 (reached at 10 rad/s^2) when the bad setpoint comes.
    JointArray q = r.start_position();
    double speed = 0.0;
    for (int k = 0; k < 100; ++k) {
      speed = std::min(0.5, speed + 10.0 * 0.004);
      q[2] += 0.004 * speed;
      ASSERT_EQ(r.cycle(q), DriverStatus::kOk);
    }
    const auto [cw_before, held] = last_rpdo(r.bus, 3);
    ASSERT_EQ(cw_before, kCwEnableOperation);
    JointSample s;
    ASSERT_EQ(r.master->read_joints_rt(s), DriverStatus::kOk);
    JointSetpoint bad;
    bad.position = q;
    bad.position[2] = c.value;
    EXPECT_EQ(r.master->send_setpoint_rt(bad), DriverStatus::kFault);
    r.clock.t += r.mc.period;
    const auto [cw, target] = last_rpdo(r.bus, 3);
    EXPECT_EQ(target, held) << "the last target, not a position made of " << c.value;
    EXPECT_EQ(cw, kCwQuickStop);
    const MasterStats st = r.master->stats();
    EXPECT_EQ(st.fault, MasterFault::kSetpointRejected);
    EXPECT_EQ(st.setpoints_rejected, 1U);
    EXPECT_EQ(st.rejection, c.why);
    EXPECT_EQ(st.rejected_joint, 2);
    EXPECT_THAT(r.master->fault_text(), HasSubstr("node 3 (joint 3)"));
    EXPECT_THAT(r.master->fault_text(), HasSubstr(to_string(c.why)));
    // The drives brake on their ramp from their own setpoint: nothing jumps.
    for (int k = 0; k < 100; ++k) {
      (void)r.cycle(q);
    }
    EXPECT_EQ(r.sim->state(2), DriveState::kQuickStopActive);
    EXPECT_NEAR(r.sim->velocity_rad_s(2), 0.0, 1e-3);
    EXPECT_EQ(r.sim->setpoint_violations(), 0U);
    EXPECT_EQ(r.sim->reaction_violations(), 0U);
  }
}

// A loop that resumes the way the real one does (rt::Cycle): from the drives' state when they
// moved on, else from its own last setpoint, with a constant commanded velocity @p v.
struct Follower {
  JointArray q{};
  JointArray v{};
  bool ignore = false;  // the bug: the plan goes on from its own last setpoint
  JointArray next(const JointSample& s, double period_s) {
    if (s.drives_moved_on && !ignore) {
      q = s.demand_position;
      v = s.demand_velocity;
    }
    for (std::size_t j = 0; j < kJoints; ++j) {
      q[j] += v[j] * period_s;
    }
    return q;
  }
  auto step(double period_s) {
    return [this, period_s](const JointSample& s) { return next(s, period_s); };
  }
};

// Missed slots (the loop stalled): the drives extrapolate 0x2070 periods, then brake on 0x6085,
// never hold a moving target; the master reports where they went and a loop that continues
// from there breaks no limit.
struct StallRun {
  Rig r;
  Follower loop;
  JointSample s;
  explicit StallRun(bool ignore) {
    r.mc.extrapolation_periods = 2;
    r.mc.quick_stop_decel_rad_s2 = 8.0;
    r.master = std::make_unique<Cia402Master>(r.bus.master, r.clock, r.mc);
    r.master->start();
    loop.q = r.start_position();
    loop.ignore = ignore;
    for (int k = 0; k < 60; ++k) {  // accelerate joint 2 to 0.4 rad/s at 10 rad/s^2
      loop.v[1] = std::min(0.4, loop.v[1] + 10.0 * 0.004);
      EXPECT_EQ(r.cycle_with(loop.step(0.004), &s), DriverStatus::kOk);
    }
    EXPECT_EQ(r.sim->missing_setpoints(), 0U);
  }
  void stall(int slots, int cycles_after) {
    r.clock.t += slots * r.mc.period;
    for (int k = 0; k < cycles_after; ++k) {
      (void)r.cycle_with(loop.step(0.004), &s);
      if (k == 0) {
        first = s;
      }
    }
  }
  JointSample first;
};

TEST(Cia402Master, MissedPeriodsAreExtrapolatedThenBrakedAndTheLoopContinuesFromThere) {
  StallRun run(false);
  const double before = run.r.sim->position_rad(1);
  run.stall(6, 1);
  EXPECT_TRUE(run.first.drives_moved_on);
  // 6 periods on the drive's own timer and the SYNC's period: the first takes the last
  // setpoint, the other 6 have none (2 extrapolated, 4 braking joint 2 from 0.4 rad/s).
  EXPECT_EQ(run.r.sim->held_periods(), 6U);
  EXPECT_EQ(run.r.sim->missing_setpoints(), 6U * kJoints);
  EXPECT_EQ(run.r.sim->extrapolated(), 2U * kJoints);
  EXPECT_EQ(run.r.sim->braked(), 4U);
  EXPECT_NEAR(run.first.demand_velocity[1], 0.4 - 4 * 8.0 * 0.004, 1e-4);
  EXPECT_GT(run.r.sim->position_rad(1), before + 0.004);  // moved on, no stop
  run.stall(0, 60);
  EXPECT_EQ(run.r.master->stats().drives_moved_on, 1U);
  EXPECT_FALSE(run.s.drives_moved_on);  // the drives follow the loop again
  EXPECT_EQ(run.r.sim->setpoint_violations(), 0U);
  EXPECT_EQ(run.r.sim->reaction_violations(), 0U);
  EXPECT_FALSE(run.r.master->faulted());
}

// A master gone for good (its process stalled and killed: the service watchdog): the drives'
// own SYNC watch runs their periods as they fall due, extrapolating, then braking to rest
// within the limits, without a SYNC ever coming again.
TEST(Cia402Master, DrivesWhoseMasterWentSilentBrakeToRestOnTheirOwn) {
  StallRun run(false);
  const std::chrono::nanoseconds silent_from = run.r.clock.t;
  // Within the watch (10 periods, at least 250 ms) nothing runs: a late SYNC may still come.
  run.r.sim->poll(silent_from + std::chrono::milliseconds(200));
  EXPECT_EQ(run.r.sim->held_periods(), 0U);
  for (int ms = 260; ms <= 1000; ms += 5) {
    run.r.sim->poll(silent_from + std::chrono::milliseconds(ms));
  }
  EXPECT_GE(run.r.sim->watched_periods(), 240U);  // every 4 ms period of the second
  EXPECT_EQ(run.r.sim->held_periods(), run.r.sim->watched_periods());
  EXPECT_EQ(run.r.sim->extrapolated(), 2U * kJoints);
  EXPECT_GT(run.r.sim->braked(), 10U);  // 0.4 rad/s at 8 rad/s^2: 13 periods
  EXPECT_NEAR(run.r.sim->velocity_rad_s(1), 0.0, 1e-6);
  EXPECT_EQ(run.r.sim->setpoint_violations(), 0U);
  EXPECT_EQ(run.r.sim->reaction_violations(), 0U);
}

// A loop that ignored where the drives went and went on from its own last setpoint would make
// them jump: the drives' check finds a small one, the master's defence refuses a large one.
TEST(Cia402Master, ALoopThatIgnoresWhereTheDrivesWentIsFound) {
  {
    StallRun run(true);
    run.stall(1, 20);  // one extrapolated period: the plan's setpoint is a period behind
    EXPECT_GT(run.r.sim->setpoint_violations(), 0U) << "a jump the drives' check must find";
    EXPECT_EQ(run.r.sim->reaction_violations(), 0U);
    EXPECT_FALSE(run.r.master->faulted());
  }
  {
    StallRun run(true);
    run.stall(15, 20);  // ~0.012 rad behind: faster than 2 rad/s back
    EXPECT_EQ(run.r.master->stats().fault, MasterFault::kSetpointRejected);
    EXPECT_EQ(run.r.master->stats().rejection, SetpointRejection::kTooFast);
    EXPECT_EQ(run.r.sim->setpoint_violations(), 0U);
    EXPECT_EQ(run.r.sim->reaction_violations(), 0U);
  }
}

// The old behaviour, holding a moving target for a missed period, is what the drives' check
// finds: without extrapolation and with a ramp steeper than the joint can follow, a missed
// period is a violation of the reaction itself (the reaction is judged too).
TEST(Cia402Master, AReactionOutsideTheLimitsIsCountedAsTheDrivesOwn) {
  Rig r;
  r.mc.extrapolation_periods = 0;
  r.mc.quick_stop_decel_rad_s2 = 1000.0;  // a hold, practically
  r.master = std::make_unique<Cia402Master>(r.bus.master, r.clock, r.mc);
  r.master->start();
  Follower loop;
  loop.q = r.start_position();
  JointSample s;
  for (int k = 0; k < 60; ++k) {
    loop.v[1] = std::min(0.4, loop.v[1] + 10.0 * 0.004);
    ASSERT_EQ(r.cycle_with(loop.step(0.004), &s), DriverStatus::kOk);
  }
  r.clock.t += 2 * r.mc.period;
  for (int k = 0; k < 20; ++k) {
    ASSERT_EQ(r.cycle_with(loop.step(0.004), &s), DriverStatus::kOk);
  }
  EXPECT_GT(r.sim->reaction_violations(), 0U);
  EXPECT_EQ(r.sim->setpoint_violations(), 0U)  // the loop continued from where they stopped
      << ::testing::PrintToString(r.sim->violation_log());
}

// A setpoint the cycle could only send after the next period began would be applied a period
// late (a jump): it is not sent, the drives' reaction covers the period, and the next cycle
// continues from where it took them.
TEST(Cia402Master, ASetpointTooLateForItsPeriodIsNotSent) {
  Rig r;
  r.master->start();
  Follower loop;
  loop.q = r.start_position();
  JointSample s;
  for (int k = 0; k < 20; ++k) {  // joint 4 to 0.3 rad/s at 10 rad/s^2
    loop.v[3] = std::min(0.3, loop.v[3] + 10.0 * 0.004);
    ASSERT_EQ(r.cycle_with(loop.step(0.004), &s), DriverStatus::kOk);
  }
  // This cycle overran: the setpoint is ready only after the next slot.
  ASSERT_EQ(r.master->read_joints_rt(s), DriverStatus::kOk);
  r.clock.t += r.mc.period + std::chrono::microseconds(100);
  (void)loop.next(s, 0.004);
  JointSetpoint sp;
  sp.position = loop.q;
  const std::size_t frames = r.bus.log.size();
  EXPECT_EQ(r.master->send_setpoint_rt(sp), DriverStatus::kNoData);
  EXPECT_EQ(r.bus.log.size(), frames) << "no RPDO went out";
  EXPECT_EQ(r.master->stats().setpoints_late, 1U);
  r.clock.t = r.clock.t - std::chrono::microseconds(100) + r.mc.period;  // the next free slot
  for (int k = 0; k < 30; ++k) {
    ASSERT_EQ(r.cycle_with(loop.step(0.004), &s), DriverStatus::kOk);
    if (k == 0) {
      EXPECT_TRUE(s.drives_moved_on);
    }
  }
  EXPECT_EQ(r.sim->setpoint_violations(), 0U) << ::testing::PrintToString(r.sim->violation_log());
  EXPECT_EQ(r.sim->reaction_violations(), 0U);
  EXPECT_FALSE(r.master->faulted());
}

// The three ways a report or a setpoint can belong to another period than the one it seems to
// (CI: drives that replied up to 92 ms late under the emulator, and 3 to 5 setpoints the drives
// counted as limit violations). Joint 2 moves at 0.4 rad/s, the master's loop resumes as the
// real one does.
struct WindowRun {
  Rig r;
  Follower loop;
  JointSample s;
  WindowRun() {
    r.mc.missed_tpdo_limit = 10;
    r.master = std::make_unique<Cia402Master>(r.bus.master, r.clock, r.mc);
    r.master->start();
    loop.q = r.start_position();
    for (int k = 0; k < 60; ++k) {
      loop.v[1] = std::min(0.4, loop.v[1] + 10.0 * 0.004);
      EXPECT_EQ(r.cycle_with(loop.step(0.004), &s), DriverStatus::kOk);
    }
  }
  // No limit broken, by the master's setpoints or the drives' reactions; no fault.
  void expect_clean() const {
    EXPECT_EQ(r.sim->setpoint_violations(), 0U) << ::testing::PrintToString(r.sim->violation_log());
    EXPECT_EQ(r.sim->reaction_violations(), 0U);
    EXPECT_FALSE(r.master->faulted()) << r.master->fault_text();
  }
  std::uint64_t moved_on_after(int cycles) {
    std::uint64_t moved = 0;
    for (int k = 0; k < cycles; ++k) {
      (void)r.cycle_with(loop.step(0.004), &s);
      moved += s.drives_moved_on ? 1 : 0;
    }
    return moved;
  }
};

// The drives' process stalled for four SYNCs and then works through them at once: the reports
// of the four earlier SYNCs would arrive in this cycle's window before this SYNC's. The drives
// send a synchronous TPDO only inside the synchronous window (0x1007) after its SYNC, so the
// master gets this SYNC's report alone and continues from where the drives went.
TEST(Cia402Master, ADriveLateWithItsReportsIsNeverTakenForThisSync) {
  WindowRun run;
  run.r.bus.drive_stalled = true;
  for (int k = 0; k < 4; ++k) {
    EXPECT_EQ(run.r.cycle_with(run.loop.step(0.004), &run.s), DriverStatus::kNoData);
  }
  run.r.bus.drive_stalled = false;  // it catches up at the next SYNC
  EXPECT_GE(run.moved_on_after(40), 1U);
  EXPECT_EQ(run.r.sim->syncs(), 60U + 4U + 40U);
  EXPECT_EQ(run.r.sim->tpdo_window_expired(), 4U * kJoints) << "the four late SYNCs unanswered";
  run.expect_clean();
}

// The loop passed its send check and was then preempted for three periods before its RPDOs went
// out: the drives, which ran those periods on their own timer, discard a synchronous RPDO that
// comes after the window of the last SYNC (CiA 301), instead of taking a target computed for a
// period long gone.
TEST(Cia402Master, ASetpointThatReachesTheDrivesAfterItsWindowIsDiscarded) {
  WindowRun run;
  run.r.bus.preempt_before_rpdo = 3 * run.r.mc.period;
  (void)run.r.cycle_with(run.loop.step(0.004), &run.s);
  EXPECT_GE(run.moved_on_after(40), 1U);
  EXPECT_EQ(run.r.sim->rpdo_discarded(), 1U * kJoints);
  run.expect_clean();
}

// The loop woke half a period late, so its next SYNC follows after half a period, inside the
// window of the one before, and the drives were stalled over it: the earlier SYNC's report
// (sent inside its window, so not discarded) arrives after this SYNC. A report inside the
// earlier SYNC's window from a node that had not answered that SYNC is not taken for this one;
// the cycle has no report (the setpoint is withheld) and the next continues from the drives.
TEST(Cia402Master, AReportInsideTheWindowOfTheSyncBeforeIsNotTakenForThisOne) {
  WindowRun run;
  const auto half = run.r.mc.period / 2;
  run.r.clock.t += half;  // the late wake
  run.r.bus.drive_stalled = true;
  EXPECT_EQ(run.r.cycle_with(run.loop.step(0.004), &run.s), DriverStatus::kNoData);
  run.r.bus.drive_stalled = false;
  run.r.clock.t -= half;  // the next slot is on time again
  EXPECT_EQ(run.r.cycle_with(run.loop.step(0.004), &run.s), DriverStatus::kNoData);
  EXPECT_GE(run.r.master->stats().node[1].tpdo_uncertain, 2U);  // TPDO1 and TPDO2 of one SYNC
  EXPECT_GE(run.moved_on_after(40), 1U);
  run.expect_clean();
}

// Fault injection for the target stage's own test: one target goes out off by the set amount,
// past every check, and the drives' check finds it.
TEST(Cia402Master, TheInjectedSetpointJumpReachesTheDrivesAndTheirCheckFindsIt) {
  Rig r;
  r.mc.inject_jump_at_cycle = 20;
  r.mc.inject_jump_rad = 0.005;  // 1.25 rad/s in one period: below the velocity limit
  r.master = std::make_unique<Cia402Master>(r.bus.master, r.clock, r.mc);
  r.master->start();
  for (int k = 0; k < 40; ++k) {
    ASSERT_EQ(r.cycle(r.start_position()), DriverStatus::kOk);
  }
  EXPECT_GT(r.sim->setpoint_violations(), 0U);
  EXPECT_EQ(r.sim->reaction_violations(), 0U);
}

}  // namespace
}  // namespace linetrack::drivers::canopen
