// The RSI driver against the controller simulator on 127.0.0.1: the exchange, the corrections,
// each bad input with its counter, the controller's timeout. No assertion on timing: counts that
// depend on the machine's load (late replies, missing cycles) are only reported.
#include "linetrack/drivers/rsi/rsi_robot.hpp"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <functional>
#include <iomanip>
#include <iostream>
#include <map>
#include <numbers>
#include <random>
#include <sstream>
#include <thread>

#include "../udp_port.hpp"
#include "linetrack/drivers/rsi/controller_sim.hpp"
#include "linetrack/drivers/rsi/ipoc_clock.hpp"

namespace rsi = linetrack::drivers::rsi;
using linetrack::drivers::DriverStatus;
using linetrack::drivers::JointSample;
using linetrack::drivers::JointSetpoint;

namespace {

std::string ethernet_xml(std::uint16_t port, bool holdon) {
  const std::string h = holdon ? "1" : "0";
  std::string x = "<ROOT><CONFIG><IP_NUMBER>127.0.0.1</IP_NUMBER><PORT>" + std::to_string(port) +
                  "</PORT><SENTYPE>LineTrack</SENTYPE><ONLYSEND>FALSE</ONLYSEND></CONFIG>\n"
                  "<SEND><ELEMENTS>\n"
                  "<ELEMENT TAG=\"DEF_AIPos\" TYPE=\"DOUBLE\" INDX=\"INTERNAL\" />\n"
                  "<ELEMENT TAG=\"DEF_ASPos\" TYPE=\"DOUBLE\" INDX=\"INTERNAL\" />\n"
                  "<ELEMENT TAG=\"DEF_Delay\" TYPE=\"LONG\" INDX=\"INTERNAL\" />\n"
                  "</ELEMENTS></SEND>\n<RECEIVE><ELEMENTS>\n";
  for (int j = 1; j <= 6; ++j) {
    x += "<ELEMENT TAG=\"AK.A" + std::to_string(j) + "\" TYPE=\"DOUBLE\" INDX=\"" +
         std::to_string(j) + "\" HOLDON=\"" + h + "\" />\n";
  }
  x += "<ELEMENT TAG=\"Stop\" TYPE=\"BOOL\" INDX=\"7\" HOLDON=\"0\" "
       "/>\n</ELEMENTS></RECEIVE></ROOT>\n";
  return x;
}

constexpr std::array<double, 6> kStart{-0.5, -1.0, 0.2, 0.0, -1.0, 0.0};

struct Rig {
  rsi::RsiRobotConfig driver;
  rsi::ControllerSimConfig controller;

  explicit Rig(rsi::CorrectionMode mode = rsi::CorrectionMode::kAbsolute) {
    const std::uint16_t port = free_udp_port();
    const bool holdon = mode == rsi::CorrectionMode::kAbsolute;
    const rsi::EthernetConfig e =
        rsi::parse_ethernet_config(ethernet_xml(port, holdon), "test.xml");
    driver.ethernet = e;
    driver.mode = mode;
    driver.connect_timeout = std::chrono::seconds(5);
    // A loaded machine stalls the controller's thread (ordinary priority) now and then: a stall
    // must not end a test of something else. The tests of the missing-packet rule and of the
    // controller's timeout set their own.
    driver.max_missing = 1000;
    controller.ethernet = e;
    controller.mode = mode;
    controller.initial_rad = kStart;
    for (auto& d : controller.dynamics) {
      d = {1, 8.0, 0.8};
    }
    controller.velocity_max.fill(3.0);
    controller.acceleration_max.fill(30.0);
    controller.timeout = 1000;
    controller.timeout_rule = rsi::TimeoutRule::kConsecutive;
  }
};

/// The loop's end after the controller's: five packets missing in a row once it has ended (or
/// max_missing before that, the driver's own rule).
bool exchange_over(const rsi::RsiRobot& robot, const Rig& rig, bool controller_done) {
  const std::uint32_t missing = robot.stats().max_consecutive_missing;
  return missing >= (controller_done ? std::min<std::uint32_t>(5, rig.driver.max_missing)
                                     : rig.driver.max_missing);
}

/// Runs the controller for @p cycles in a thread and the driver loop until it stops sending;
/// @p command gives the setpoint of each cycle (tick since start, position read).
struct Exchange {
  rsi::RsiStats driver;
  rsi::ControllerSimStats controller;
  std::array<double, 6> final_setpoint{};
  std::array<double, 6> final_position{};
  std::vector<DriverStatus> read_status;
  std::vector<DriverStatus> send_status;
};

Exchange run_exchange(Rig& rig, std::int64_t cycles,
                      const std::function<bool(std::int64_t, JointSetpoint&)>& command) {
  Exchange out;
  rsi::RsiRobot robot(rig.driver);
  rsi::ControllerSim controller(rig.controller);
  std::atomic<bool> stop{false};
  std::atomic<bool> done{false};
  std::thread t([&] {
    controller.run(stop, cycles);
    done.store(true);
  });
  robot.start();
  std::int64_t first = -1;
  for (int i = 0; i < cycles + 50; ++i) {
    const linetrack::drivers::CycleWake w = robot.wait_cycle_rt();
    if (first < 0) {
      first = w.tick;
    }
    JointSample s;
    out.read_status.push_back(robot.read_joints_rt(s));
    if (!w.arrived && exchange_over(robot, rig, done.load())) {
      break;  // the controller ended
    }
    JointSetpoint sp;
    if (command(w.tick - first, sp)) {
      out.send_status.push_back(robot.send_setpoint_rt(sp));
    }
  }
  stop = true;
  t.join();
  out.driver = robot.stats();
  out.controller = controller.stats();
  out.final_setpoint = controller.setpoint();
  out.final_position = controller.position();
  return out;
}

/// A smooth move of every axis by @p amplitude rad over @p steps cycles, then holding.
std::function<bool(std::int64_t, JointSetpoint&)> smooth_move(double amplitude,
                                                              std::int64_t steps) {
  return [=](std::int64_t k, JointSetpoint& sp) {
    const double x = std::min(1.0, static_cast<double>(k) / static_cast<double>(steps));
    const double s = 0.5 - 0.5 * std::cos(std::numbers::pi * x);
    for (std::size_t j = 0; j < 6; ++j) {
      sp.position[j] = kStart[j] + amplitude * s;
    }
    return true;
  };
}

}  // namespace

TEST(RsiRobot, AbsoluteCorrectionsMoveTheArmToTheCommandedJoints) {
  Rig rig;
  const Exchange x = run_exchange(rig, 400, smooth_move(0.05, 200));
  // One reply per packet at most, and the controller took no reply the driver did not send.
  EXPECT_LE(x.driver.replies, x.driver.packets);
  EXPECT_LE(x.controller.replies, static_cast<std::int64_t>(x.driver.replies));
  std::cout << "driver: " << x.driver.packets << " packets, " << x.driver.replies << " replies ("
            << x.driver.late_replies << " late), " << x.driver.missing
            << " missing; controller: " << x.controller.replies << " in time, " << x.controller.late
            << " late\n";
  EXPECT_EQ(x.controller.bad_replies, 0) << x.controller.last_bad_reply;
  EXPECT_EQ(x.driver.malformed + x.driver.foreign + x.driver.oversize, 0u);
  EXPECT_EQ(x.driver.refused_setpoints, 0u);
  EXPECT_GT(x.driver.replies, 300u);
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(x.final_setpoint[j], kStart[j] + 0.05, 2e-6) << "A" << j + 1;
    EXPECT_NEAR(x.final_position[j], kStart[j] + 0.05, 1e-3) << "A" << j + 1;
  }
  // No limit check here: this raw trajectory does not resume from a hold the controller made
  // after a late reply (the loop's limiter does; the closed-loop test judges that).
}

TEST(RsiRobot, RelativeCorrectionsReachTheSameJoints) {
  Rig rig(rsi::CorrectionMode::kRelative);
  const Exchange x = run_exchange(rig, 400, smooth_move(0.05, 200));
  EXPECT_EQ(x.controller.bad_replies, 0) << x.controller.last_bad_reply;
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(x.final_setpoint[j], kStart[j] + 0.05, 1e-5) << "A" << j + 1;
  }
}

TEST(RsiRobot, TheHoldonTheModeForbidsIsRefusedByFileLineAndTag) {
  Rig rig(rsi::CorrectionMode::kAbsolute);
  rig.driver.mode = rsi::CorrectionMode::kRelative;  // the file has HOLDON=1
  try {
    rsi::RsiRobot robot(rig.driver);
    FAIL() << "accepted";
  } catch (const rsi::RsiError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("test.xml:"), std::string::npos) << m;
    EXPECT_NE(m.find("AK.A1"), std::string::npos) << m;
    EXPECT_NE(m.find("HOLDON=1"), std::string::npos) << m;
  }
}

TEST(RsiRobot, ALoopPeriodThatIsNotTheRobotsCycleIsAClearError) {
  Rig rig;
  rig.controller.cycle = std::chrono::milliseconds(12);
  rsi::RsiRobot robot(rig.driver);
  rsi::ControllerSim controller(rig.controller);
  std::atomic<bool> stop{false};
  std::thread t([&] { controller.run(stop, 20); });
  try {
    robot.start();
    ADD_FAILURE() << "accepted a 12 ms robot with a 4 ms loop";
  } catch (const rsi::RsiError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("loop.period_s"), std::string::npos) << m;
    EXPECT_NE(m.find("12 ms"), std::string::npos) << m;
  }
  stop = true;
  t.join();
}

TEST(RsiRobot, EachBadRobotPacketIsCountedByItsName) {
  Rig rig;
  rig.controller.faults.garbage_at = 50;
  rig.controller.faults.oversize_at = 60;
  rig.controller.faults.duplicate_at = 70;
  rig.controller.faults.reorder_at = 80;
  rig.controller.faults.drop_from = 100;
  rig.controller.faults.drop_count = 1;
  const Exchange x = run_exchange(rig, 200, smooth_move(0.02, 100));
  EXPECT_EQ(x.driver.malformed, 1u);
  EXPECT_EQ(x.driver.oversize, 1u);
  EXPECT_EQ(x.driver.duplicated, 1u);
  EXPECT_EQ(x.driver.reordered, 1u);
  // The held-back packet 80 and the dropped 100: IPOCs the loop skipped.
  EXPECT_EQ(x.driver.lost, 2u);
  EXPECT_EQ(x.driver.refused_setpoints, 0u);
  EXPECT_NE(x.driver.last_scan_error.name(), "");
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(x.final_setpoint[j], kStart[j] + 0.02, 2e-6);
  }
}

TEST(RsiRobot, PacketsFromAnotherSenderAreNeverAnswered) {
  Rig rig;
  rig.driver.connect_timeout = std::chrono::milliseconds(100);
  rsi::RsiRobot robot(rig.driver);
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in from{};
  from.sin_family = AF_INET;
  inet_pton(AF_INET, "127.0.0.2", &from.sin_addr);  // loopback, not the controller's address
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&from), sizeof(from)), 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(rig.driver.ethernet.port);
  inet_pton(AF_INET, "127.0.0.1", &to.sin_addr);
  const std::string p =
      "<Rob Type=\"KUKA\"><AIPos A1=\"0\" A2=\"0\" A3=\"0\" A4=\"0\" A5=\"0\" A6=\"0\"/>"
      "<ASPos A1=\"0\" A2=\"0\" A3=\"0\" A4=\"0\" A5=\"0\" A6=\"0\"/><Delay D=\"0\"/>"
      "<IPOC>100</IPOC></Rob>";
  for (int i = 0; i < 3; ++i) {
    sendto(fd, p.data(), p.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof(to));
  }
  EXPECT_THROW(robot.start(), rsi::RsiError);
  EXPECT_EQ(robot.stats().foreign, 3u);
  EXPECT_EQ(robot.stats().replies, 0u);
  char buf[64];
  EXPECT_LT(recv(fd, buf, sizeof(buf), MSG_DONTWAIT), 0);  // nothing came back
  close(fd);
}

TEST(RsiRobot, ASetpointBeyondTheCorrectionLimitsOrNotFiniteIsNeverSent) {
  for (const double bad : {std::numeric_limits<double>::quiet_NaN(), 0.1 /* rad: 5.7 deg */}) {
    Rig rig;
    const Exchange x = run_exchange(rig, 120, [&](std::int64_t k, JointSetpoint& sp) {
      for (std::size_t j = 0; j < 6; ++j) {
        sp.position[j] = kStart[j] + (k >= 50 && j == 2 ? bad : 0.0);
      }
      return true;
    });
    EXPECT_GT(x.driver.refused_setpoints, 0u) << bad;
    EXPECT_NE(std::find(x.send_status.begin(), x.send_status.end(), DriverStatus::kFault),
              x.send_status.end());
    // The controller never saw it: its setpoint is still the start.
    // (to the 4 decimals of a degree the controller reports its start setpoint with)
    EXPECT_NEAR(x.final_setpoint[2], kStart[2], 2e-6) << bad;
    EXPECT_EQ(x.controller.bad_replies, 0);
  }
}

TEST(RsiRobot, RobotPacketsThatStopForGoodEndInAFaultAfterMaxMissing) {
  Rig rig;
  rig.driver.max_missing = 5;
  rig.controller.faults.drop_from = 60;
  rig.controller.faults.drop_count = -1;
  const Exchange x = run_exchange(rig, 200, smooth_move(0.0, 1));
  EXPECT_TRUE(x.driver.stopped_by_missing);
  EXPECT_GE(x.driver.max_consecutive_missing, rig.driver.max_missing);
  EXPECT_NE(std::find(x.read_status.begin(), x.read_status.end(), DriverStatus::kFault),
            x.read_status.end());
}

TEST(RsiRobot, TheControllersTimeoutStopsRsiAndTheDriverSeesIt) {
  Rig rig;
  rig.driver.max_missing = 5;
  rig.controller.timeout = 5;
  // The sensor stops answering from cycle 40 on (as a hung application would).
  const Exchange x = run_exchange(rig, 400, [](std::int64_t k, JointSetpoint& sp) {
    sp.position = kStart;
    return k < 40;
  });
  EXPECT_TRUE(x.controller.stopped_by_timeout);
  EXPECT_LT(x.controller.cycles, 400);
  EXPECT_TRUE(x.driver.stopped_by_missing);
  EXPECT_GE(x.driver.robot_delay, 4);  // the last Delay the controller reported
}

namespace {

/// A controller scripted packet by packet from the test's own thread (no timing of its own):
/// the order in which packets reach the driver is the test's, so each case of a late robot
/// packet happens every time, whatever the machine's load.
struct ScriptedController {
  int fd = -1;
  sockaddr_in to{};
  std::array<double, 6> setpoint_deg{};  ///< what it reports as ASPos (and AIPos)
  std::array<double, 6> start_deg{};
  std::array<double, 6> lag_deg{};  ///< AIPos = ASPos - lag: the servo still settling

  explicit ScriptedController(std::uint16_t port) {
    fd = socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
    bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a));
    to.sin_family = AF_INET;
    to.sin_port = htons(port);
    inet_pton(AF_INET, "127.0.0.1", &to.sin_addr);
    for (std::size_t j = 0; j < 6; ++j) {
      start_deg[j] = std::round(kStart[j] * 180.0 / std::numbers::pi * 1e4) * 1e-4;
    }
    setpoint_deg = start_deg;
  }
  ~ScriptedController() { close(fd); }
  ScriptedController(const ScriptedController&) = delete;
  ScriptedController& operator=(const ScriptedController&) = delete;

  void send_packet(std::int64_t n) const {
    std::ostringstream p;
    p << std::fixed << std::setprecision(4) << "<Rob Type=\"KUKA\">";
    for (const char* name : {"AIPos", "ASPos"}) {
      const bool actual = name[1] == 'I';
      p << "<" << name;
      for (std::size_t j = 0; j < 6; ++j) {
        p << " A" << j + 1 << "=\"" << setpoint_deg[j] - (actual ? lag_deg[j] : 0.0) << "\"";
      }
      p << "/>";
    }
    p << "<Delay D=\"0\"/><IPOC>" << 1000 + 4 * n << "</IPOC></Rob>";
    const std::string s = p.str();
    sendto(fd, s.data(), s.size(), 0, reinterpret_cast<const sockaddr*>(&to), sizeof(to));
  }

  /// Every reply queued now: IPOC -> corrections (deg).
  std::map<std::int64_t, std::array<double, 6>> replies() const {
    std::map<std::int64_t, std::array<double, 6>> out;
    std::array<char, 2048> buf{};
    while (true) {
      const ssize_t k = recv(fd, buf.data(), buf.size() - 1, MSG_DONTWAIT);
      if (k <= 0) {
        return out;
      }
      const std::string r(buf.data(), static_cast<std::size_t>(k));
      const auto ipoc_at = r.find("<IPOC>");
      const auto ak = r.find("<AK");
      if (ipoc_at == std::string::npos || ak == std::string::npos) {
        continue;
      }
      std::array<double, 6> c{};
      for (std::size_t j = 0; j < 6; ++j) {
        // (no "A" + std::to_string(): GCC 12's false -Wrestrict inside it under -Werror)
        const std::array<char, 5> key{'A', static_cast<char>('1' + j), '=', '"', '\0'};
        const auto at = r.find(key.data(), ak);
        c[j] = std::strtod(r.c_str() + at + 4, nullptr);
      }
      out[(std::strtoll(r.c_str() + ipoc_at + 6, nullptr, 10) - 1000) / 4] = c;
    }
  }
  /// Takes the reply to packet @p n if there is one (absolute corrections).
  void take(const std::map<std::int64_t, std::array<double, 6>>& r, std::int64_t n) {
    const auto it = r.find(n);
    if (it != r.end()) {
      for (std::size_t j = 0; j < 6; ++j) {
        setpoint_deg[j] = start_deg[j] + it->second[j];
      }
    }
  }
};

double plan_deg(std::size_t j, std::int64_t n) {
  return std::round(kStart[j] * 180.0 / std::numbers::pi * 1e4) * 1e-4 +
         0.01 * static_cast<double>(std::max<std::int64_t>(n - 4, 0));
}

JointSetpoint plan(std::int64_t n) {
  JointSetpoint sp;
  for (std::size_t j = 0; j < 6; ++j) {
    sp.position[j] = plan_deg(j, n) * std::numbers::pi / 180.0;
  }
  return sp;
}

}  // namespace

TEST(RsiRobot, ALatePacketIsAnsweredWithAContinuationOfWhereTheControllerIsNeverWithAJump) {
  Rig rig;
  rsi::RsiRobot robot(rig.driver);
  ScriptedController ctrl(rig.driver.ethernet.port);
  for (std::int64_t n = 0; n < 3; ++n) {
    ctrl.send_packet(n);
  }
  robot.start();
  (void)ctrl.replies();
  JointSample s;
  // The first wait takes the socket over; nothing is queued: a cycle without a packet.
  EXPECT_FALSE(robot.wait_cycle_rt().arrived);
  (void)robot.read_joints_rt(s);
  (void)robot.send_setpoint_rt(plan(3));
  auto normal = [&](std::int64_t n) {
    ctrl.send_packet(n);
    const linetrack::drivers::CycleWake w = robot.wait_cycle_rt();
    EXPECT_TRUE(w.arrived) << n;
    EXPECT_EQ(robot.read_joints_rt(s), DriverStatus::kOk) << n;
    EXPECT_EQ(robot.send_setpoint_rt(plan(n)), DriverStatus::kOk) << n;
    ctrl.take(ctrl.replies(), n);
  };
  auto without_packet = [&](std::int64_t n) {
    EXPECT_FALSE(robot.wait_cycle_rt().arrived) << n;
    EXPECT_EQ(robot.read_joints_rt(s), DriverStatus::kNoData) << n;
    EXPECT_EQ(robot.send_setpoint_rt(plan(n)), DriverStatus::kNoData) << n;  // kept: pending
  };
  for (std::int64_t n = 4; n < 10; ++n) {
    normal(n);
  }
  const std::uint64_t holds0 = robot.stats().controller_holds;

  // 1) Packet 10 late, the controller had taken the reply to 9: answered with what cycle 10
  //    computed (the loop's own continuation). Then packet 11 late too and the controller, which
  //    got that reply too late, held: packet 12 comes in time and shows it.
  without_packet(10);
  ctrl.send_packet(10);
  without_packet(11);  // the wait answers packet 10, then times out
  auto r = ctrl.replies();
  ASSERT_EQ(r.count(10), 1u);
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(r[10][j], plan_deg(j, 10) - ctrl.start_deg[j], 1e-5) << "A" << j + 1;
  }
  ctrl.take(r, 10);  // in its window: taken
  ctrl.send_packet(11);
  // held at 11 (the reply will come too late): packet 12 reports plan 10 still
  ctrl.send_packet(12);
  EXPECT_TRUE(robot.wait_cycle_rt().arrived);
  r = ctrl.replies();  // the reply to 11 (late): the pending one, it continues plan 10
  if (r.count(11) == 1) {
    EXPECT_NEAR(r[11][0], plan_deg(0, 11) - ctrl.start_deg[0], 1e-5);
  }
  ASSERT_EQ(robot.read_joints_rt(s), DriverStatus::kOk);
  EXPECT_TRUE(s.drives_moved_on);  // not where the loop commanded last: it held
  EXPECT_EQ(robot.stats().controller_holds, holds0 + 1);
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(s.demand_position[j] * 180.0 / std::numbers::pi, plan_deg(j, 10), 1e-4);
    EXPECT_NEAR(s.demand_velocity[j], 0.0, 1e-9) << "A" << j + 1;  // it stood still
  }
  // A loop would now continue from (plan 10, at rest); the script holds there, then goes on.
  JointSetpoint here;
  for (std::size_t j = 0; j < 6; ++j) {
    here.position[j] = plan_deg(j, 10) * std::numbers::pi / 180.0;
  }
  EXPECT_EQ(robot.send_setpoint_rt(here), DriverStatus::kOk);
  ctrl.take(ctrl.replies(), 12);
  for (std::int64_t n = 13; n < 20; ++n) {
    normal(n);
  }

  // 2) Packets 20 and 21 both late (a robot packet delayed by more than a cycle): the controller
  //    held at 20 and 21. The reply to 21 must not be what cycle 21 computed (two cycles ahead of
  //    where the controller stands): it continues the controller's setpoint at its velocity.
  const std::uint64_t extrapolated0 = robot.stats().late_extrapolated;
  without_packet(20);
  without_packet(21);
  const std::array<double, 6> held = ctrl.setpoint_deg;  // plan 19
  ctrl.send_packet(20);
  ctrl.send_packet(21);
  ctrl.send_packet(22);
  EXPECT_TRUE(robot.wait_cycle_rt().arrived);  // 20, 21 answered late; 22 in time
  r = ctrl.replies();
  // Both late answers are continuations of the controller's setpoint (20: at the velocity it
  // had, 0.01 deg per cycle; 21: after a cycle it stood still, at rest), never plan 21.
  if (r.count(20) == 1) {
    for (std::size_t j = 0; j < 6; ++j) {
      EXPECT_NEAR(r[20][j], held[j] + 0.01 - ctrl.start_deg[j], 2e-4) << "A" << j + 1;
    }
  }
  ASSERT_EQ(r.count(21), 1u) << "no reply to the late packet 21";
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(r[21][j], held[j] - ctrl.start_deg[j], 1e-4) << "A" << j + 1;
  }
  EXPECT_GE(robot.stats().late_extrapolated, extrapolated0 + 1);
  ASSERT_EQ(robot.read_joints_rt(s), DriverStatus::kOk);
  EXPECT_TRUE(s.drives_moved_on);
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(s.demand_position[j] * 180.0 / std::numbers::pi, held[j], 1e-4);
    EXPECT_NEAR(s.demand_velocity[j], 0.0, 1e-9);
  }
  robot.finish(0);
}

TEST(RsiRobot, BetweenTwoLoopsTheParkedDriverHoldsTheArmAndTheNextLoopContinuesWithoutAJump) {
  Rig rig;
  rsi::RsiRobot robot(rig.driver);
  ScriptedController ctrl(rig.driver.ethernet.port);
  for (std::int64_t n = 0; n < 3; ++n) {
    ctrl.send_packet(n);
  }
  robot.start();
  (void)ctrl.replies();
  JointSample s;
  EXPECT_FALSE(robot.wait_cycle_rt().arrived);  // takes the socket over
  (void)robot.read_joints_rt(s);
  (void)robot.send_setpoint_rt(plan(3));
  for (std::int64_t n = 4; n < 12; ++n) {  // the first loop moves the arm
    ctrl.send_packet(n);
    ASSERT_TRUE(robot.wait_cycle_rt().arrived) << n;
    ASSERT_EQ(robot.read_joints_rt(s), DriverStatus::kOk) << n;
    ASSERT_EQ(robot.send_setpoint_rt(plan(n)), DriverStatus::kOk) << n;
    ctrl.take(ctrl.replies(), n);
  }
  const std::array<double, 6> here = ctrl.setpoint_deg;  // plan 11
  const std::uint64_t replies0 = robot.stats().replies;
  // The arm trails its setpoint for a while after the loop ended (the servo's lag).
  ctrl.lag_deg = {0.02, -0.03, 0.01, 0.0, 0.0, 0.04};
  ASSERT_TRUE(robot.park());
  // Parked: every packet answered (by the set-up thread) with the correction that keeps the
  // controller's setpoint where it stands; the joints are those of the newest packet.
  for (std::int64_t n = 12; n < 22; ++n) {
    ctrl.send_packet(n);
    std::map<std::int64_t, std::array<double, 6>> r;
    for (int i = 0; i < 2000 && r.count(n) == 0; ++i) {  // bounded: the thread answers soon
      const auto got = ctrl.replies();
      r.insert(got.begin(), got.end());
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ASSERT_EQ(r.count(n), 1u) << "packet " << n << " not answered while parked";
    for (std::size_t j = 0; j < 6; ++j) {
      EXPECT_NEAR(r[n][j], here[j] - ctrl.start_deg[j], 1e-6) << "A" << j + 1;
    }
    ctrl.take(r, n);
  }
  ASSERT_EQ(robot.read_joints_rt(s), DriverStatus::kOk);
  // Parked, the joints are the newest packet's actual axes and the setpoint the controller
  // holds is reported beside them: the next loop starts there (a start at the trailing actual
  // axes was a one-cycle jump of the lag through RSI).
  ASSERT_TRUE(s.has_demand);
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(s.position[j] * 180.0 / std::numbers::pi, here[j] - ctrl.lag_deg[j], 1e-4) << j;
    EXPECT_NEAR(s.demand_position[j] * 180.0 / std::numbers::pi, here[j], 1e-4) << j;
    EXPECT_EQ(s.demand_velocity[j], 0.0) << j;
  }
  ctrl.lag_deg = {};
  // The next loop: a fresh start where the arm stands, no hold reported, no jump.
  // Its first wait takes the socket over (nothing queued: a cycle without a packet, the one
  // after the last the set-up thread answered, not one after the first loop's last); from
  // there the statistics are the loop's again (the set-up thread wrote them while parked).
  const linetrack::drivers::CycleWake w0 = robot.wait_cycle_rt();
  EXPECT_FALSE(w0.arrived);
  EXPECT_EQ(w0.tick, 22);
  EXPECT_EQ(robot.stats().replies, replies0 + 10);
  const std::uint64_t holds0 = robot.stats().controller_holds;
  for (std::int64_t n = 23; n < 30; ++n) {
    ctrl.send_packet(n);
    ASSERT_TRUE(robot.wait_cycle_rt().arrived) << n;
    s = JointSample{};
    ASSERT_EQ(robot.read_joints_rt(s), DriverStatus::kOk) << n;
    EXPECT_FALSE(s.drives_moved_on) << n;
    JointSetpoint sp;
    for (std::size_t j = 0; j < 6; ++j) {
      sp.position[j] = (here[j] + 0.01 * static_cast<double>(n - 22)) * std::numbers::pi / 180.0;
    }
    ASSERT_EQ(robot.send_setpoint_rt(sp), DriverStatus::kOk) << n;
    const auto r = ctrl.replies();
    ASSERT_EQ(r.count(n), 1u) << n;
    for (std::size_t j = 0; j < 6; ++j) {
      EXPECT_NEAR(r.at(n)[j] + ctrl.start_deg[j] - ctrl.setpoint_deg[j], 0.01, 1e-5) << n;
    }
    ctrl.take(r, n);
  }
  EXPECT_EQ(robot.stats().controller_holds, holds0);
  robot.finish(0);
  EXPECT_FALSE(robot.park());  // the session is over
}

TEST(RsiRobot, TheIpocClockMappingIsPublishedToAnotherThreadWithEveryPacket) {
  Rig rig;
  rig.controller.drift_ppm = 200.0;
  rsi::RsiRobot robot(rig.driver);
  rsi::ControllerSim controller(rig.controller);
  std::atomic<bool> stop{false};
  std::atomic<bool> done{false};
  std::thread t([&] {
    controller.run(stop, 700);
    done.store(true);
  });
  robot.start();
  // The consumer (as the camera trigger will be): takes the newest mapping whenever it looks.
  std::atomic<bool> loop_done{false};
  std::int64_t takes = 0;
  rsi::IpocMapping seen;
  std::thread consumer([&] {
    while (!loop_done.load(std::memory_order_acquire)) {
      takes += robot.take_clock_mapping(seen) ? 1 : 0;
      std::this_thread::sleep_for(std::chrono::milliseconds(3));
    }
    takes += robot.take_clock_mapping(seen) ? 1 : 0;  // the last one published
  });
  std::int64_t last_ipoc = 0;
  std::int64_t tick0 = -1;
  std::int64_t grid_checked = 0;
  for (int i = 0; i < 800; ++i) {
    const linetrack::drivers::CycleWake w = robot.wait_cycle_rt();
    tick0 = tick0 < 0 ? w.tick : tick0;
    if (w.arrived) {
      // The loop's slot n on the robot's grid is where the executive starts it (the packet's
      // IPOC on the same mapping), within the rounding of the drift's share.
      const linetrack::drivers::CycleGrid g = robot.cycle_grid();
      EXPECT_NEAR(static_cast<double>((g.at(w.tick - tick0) - w.start).count()), 0.0, 2.0);
      EXPECT_EQ(g.period, std::chrono::milliseconds(4));
      ++grid_checked;
    }
    JointSample s;
    if (robot.read_joints_rt(s) == DriverStatus::kOk) {
      // The sample carries the raw pair and its mapping.
      EXPECT_GE(s.clock.device_time, 0);
      EXPECT_EQ(s.stamp, robot.ipoc_clock().to_monotonic(s.clock.device_time));
      last_ipoc = s.clock.device_time;
    }
    if (!w.arrived && exchange_over(robot, rig, done.load())) {
      break;
    }
    JointSetpoint sp;
    sp.position = kStart;
    (void)robot.send_setpoint_rt(sp);
  }
  loop_done.store(true, std::memory_order_release);
  consumer.join();
  stop = true;
  t.join();
  ASSERT_GT(takes, 0);
  ASSERT_GT(last_ipoc, 0);
  // Every packet that arrived was checked on the grid; how many of the 700 arrived in their
  // slot is the machine's load (a hundred are enough for the drift's estimate below).
  EXPECT_GT(grid_checked, 100);
  // The grid runs at the robot's clock rate as estimated (its accuracy: IpocClock's tests).
  EXPECT_DOUBLE_EQ(robot.cycle_grid().drift * 1e6, robot.ipoc_clock().drift_ppm());
  EXPECT_NE(robot.cycle_grid().drift, 0.0);
  // What the other thread holds is the loop's estimate, exactly (the same value, not a torn one).
  EXPECT_EQ(seen.to_monotonic(last_ipoc + 4), robot.ipoc_clock().to_monotonic(last_ipoc + 4));
  EXPECT_EQ(seen.samples, robot.ipoc_clock().samples());
  std::cout << takes << " mappings taken; drift " << robot.ipoc_clock().drift_ppm()
            << " ppm (the controller's clock: 200 ppm)\n";
}

TEST(IpocClock, FindsOffsetAndDriftUnderDelayedPackets) {
  rsi::IpocClock c;
  std::mt19937_64 rng(5);
  std::exponential_distribution<double> extra(1.0 / 30e3);  // ns: mean 30 us above the minimum
  std::bernoulli_distribution spike(0.02);
  const double drift = 150e-6;
  const std::int64_t offset = 7'000'000'000;
  for (std::int64_t n = 0; n < 2000; ++n) {
    const std::int64_t ipoc = 1000 + 4 * n;
    const double robot_ns = static_cast<double>(4 * n) * 1e6 * (1.0 + drift);
    double delay = 50e3 + extra(rng) + (spike(rng) ? 3e6 : 0.0);  // some packets 3 ms late
    c.add_rt(ipoc, std::chrono::nanoseconds(offset + static_cast<std::int64_t>(robot_ns + delay)));
  }
  ASSERT_TRUE(c.drift_known());
  EXPECT_NEAR(c.drift_ppm(), 150.0, 5.0);
  const std::int64_t last = 1000 + 4 * 1999;
  const double truth = static_cast<double>(offset) + 4.0 * 1999 * 1e6 * (1.0 + drift) + 50e3;
  EXPECT_NEAR(static_cast<double>(c.to_monotonic(last).count()), truth, 20e3);
  EXPECT_GT(c.jitter_max().count(), 2'000'000);  // the late packets show as jitter
}
