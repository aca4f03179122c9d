// linetrack doctor against prepared host trees: what a tuned cabinet PC passes, what this kind
// of build machine fails, and that each finding names its fix.
#include "linetrack/firmware/doctor.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace linetrack::firmware {
namespace {

using ::testing::HasSubstr;

class DoctorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = std::filesystem::temp_directory_path() /
            ("lt-doctor-" + std::to_string(::getpid()) + "-" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(root_);
  }
  void TearDown() override { std::filesystem::remove_all(root_); }
  void put(const std::string& path, const std::string& text) {
    const auto p = root_ / path;
    std::filesystem::create_directories(p.parent_path());
    std::ofstream(p) << text << "\n";
  }
  /// A tuned cabinet PC: PREEMPT_RT, no throttling, CPU 2 isolated and tickless, IRQs on 0-1,
  /// performance governor, no deep idle state, the TSC.
  void tuned() {
    put("sys/kernel/realtime", "1");
    put("proc/sys/kernel/osrelease", "6.1.0-28-rt-amd64");
    put("proc/sys/kernel/sched_rt_runtime_us", "-1");
    put("sys/devices/system/clocksource/clocksource0/current_clocksource", "tsc");
    put("sys/devices/system/cpu/cpu2/online", "1");
    put("sys/devices/system/cpu/isolated", "2-3");
    put("sys/devices/system/cpu/nohz_full", "2-3");
    put("proc/irq/default_smp_affinity", "3");
    put("sys/devices/system/cpu/cpu2/cpufreq/scaling_governor", "performance");
    put("sys/devices/system/cpu/cpu2/cpuidle/state0/latency", "0");
    put("sys/devices/system/cpu/cpu2/cpuidle/state1/latency", "2");
  }
  DoctorReport doctor(const AppConfig& c, const ProcessRights& rights) {
    DoctorOptions o = options();
    return run_doctor(c, o, rights);
  }
  DoctorOptions options() const {
    DoctorOptions o;
    o.root = root_.string();
    o.probe = std::chrono::nanoseconds(0);
    // What netlink would say of the test's CAN interface: a CAN controller at 1 Mbit/s.
    o.can_link_of = [](const std::string&) { return CanLink{"can", 1000000U}; };
    return o;
  }
  static const DoctorCheck& find(const DoctorReport& r, const std::string& name) {
    for (const DoctorCheck& c : r.checks) {
      if (c.name == name) {
        return c;
      }
    }
    static const DoctorCheck kNone{"(missing)", CheckLevel::kFail, "", ""};
    ADD_FAILURE() << "no check " << name;
    return kNone;
  }
  static ProcessRights service_rights() {
    ProcessRights p;
    p.cap_sys_nice = true;
    p.cap_ipc_lock = true;
    p.user = "linetrack";
    return p;
  }
  std::filesystem::path root_;
};

TEST_F(DoctorTest, ATunedCabinetPcPassesEveryHostCheck) {
  tuned();
  AppConfig c;
  c.executive.cpu = 2;
  const DoctorReport r = doctor(c, service_rights());
  for (const char* name :
       {"kernel.preempt_rt", "kernel.rt_throttling", "kernel.clocksource", "loop.cpu",
        "cpu.governor", "cpu.cstates", "limits.rtprio", "limits.memlock"}) {
    EXPECT_EQ(find(r, name).level, CheckLevel::kPass) << name << ": " << find(r, name).detail;
    EXPECT_TRUE(find(r, name).fix.empty()) << name;
  }
  EXPECT_EQ(find(r, "loop.latency").level, CheckLevel::kWarn);  // no probe asked: not measured
  EXPECT_THAT(find(r, "loop.latency").detail, HasSubstr("not measured"));
  EXPECT_TRUE(r.ok());
}

TEST_F(DoctorTest, AnUntunedHostFailsAndEachFindingNamesItsFix) {
  put("proc/sys/kernel/osrelease", "6.1.0-28-amd64");  // no /sys/kernel/realtime
  put("proc/sys/kernel/sched_rt_runtime_us", "950000");
  put("proc/sys/kernel/sched_rt_period_us", "1000000");
  put("sys/devices/system/clocksource/clocksource0/current_clocksource", "hpet");
  put("sys/devices/system/cpu/cpu0/online", "1");
  put("sys/devices/system/cpu/cpu0/cpufreq/scaling_governor", "powersave");
  put("sys/devices/system/cpu/cpu0/cpuidle/state3/latency", "200");  // ignored: state0 missing
  put("sys/devices/system/cpu/cpu0/cpuidle/state0/latency", "0");
  put("sys/devices/system/cpu/cpu0/cpuidle/state1/latency", "133");
  put("sys/devices/system/cpu/cpu0/cpuidle/state1/name", "C6");
  AppConfig c;  // loop.priority 80, memory locked, no loop.cpu
  ProcessRights user;
  user.rtprio_limit = 0;
  user.memlock_bytes = 8U << 20U;
  user.user = "robot";
  const DoctorReport r = doctor(c, user);
  EXPECT_FALSE(r.ok());
  const DoctorCheck& rt = find(r, "kernel.preempt_rt");
  EXPECT_EQ(rt.level, CheckLevel::kFail);
  EXPECT_THAT(rt.detail, HasSubstr("6.1.0-28-amd64 is not PREEMPT_RT"));
  EXPECT_THAT(rt.fix, HasSubstr("linux-image-rt-amd64"));
  EXPECT_EQ(find(r, "kernel.rt_throttling").level, CheckLevel::kWarn);
  EXPECT_THAT(find(r, "kernel.rt_throttling").fix, HasSubstr("kernel.sched_rt_runtime_us = -1"));
  EXPECT_EQ(find(r, "kernel.clocksource").level, CheckLevel::kWarn);
  EXPECT_EQ(find(r, "loop.cpu").level, CheckLevel::kWarn);
  EXPECT_THAT(find(r, "loop.cpu").fix, HasSubstr("isolcpus="));
  EXPECT_EQ(find(r, "cpu.governor").level, CheckLevel::kWarn);
  EXPECT_THAT(find(r, "cpu.governor").detail, HasSubstr("powersave"));
  EXPECT_EQ(find(r, "cpu.cstates").level, CheckLevel::kWarn);
  EXPECT_THAT(find(r, "cpu.cstates").detail, HasSubstr("C6 (133 us)"));
  const DoctorCheck& prio = find(r, "limits.rtprio");
  EXPECT_EQ(prio.level, CheckLevel::kFail);
  EXPECT_THAT(prio.detail, HasSubstr("user 'robot' may not use SCHED_FIFO 80"));
  EXPECT_THAT(prio.fix, HasSubstr("LimitRTPRIO=80"));
  EXPECT_THAT(prio.fix, HasSubstr("/etc/security/limits.d/linetrack.conf"));
  const DoctorCheck& mem = find(r, "limits.memlock");
  EXPECT_EQ(mem.level, CheckLevel::kFail);
  EXPECT_THAT(mem.detail, HasSubstr("8192 KiB"));
  EXPECT_THAT(mem.fix, HasSubstr("LimitMEMLOCK=infinity"));
  // The same user with the limit raised far enough passes that check.
  user.rtprio_limit = 80;
  user.memlock_unlimited = true;
  const DoctorReport raised = doctor(c, user);
  EXPECT_EQ(find(raised, "limits.rtprio").level, CheckLevel::kPass);
  EXPECT_EQ(find(raised, "limits.memlock").level, CheckLevel::kPass);
}

TEST_F(DoctorTest, TheLoopCpuInTheDefaultIrqAffinityOrNotIsolatedIsAWarning) {
  tuned();
  put("proc/irq/default_smp_affinity", "f");  // CPUs 0-3 take IRQs, the loop's too
  AppConfig c;
  c.executive.cpu = 2;
  EXPECT_EQ(find(doctor(c, service_rights()), "loop.cpu").level, CheckLevel::kWarn);
  c.executive.cpu = 7;  // no such CPU in the tree
  EXPECT_EQ(find(doctor(c, service_rights()), "loop.cpu").level, CheckLevel::kFail);
}

TEST_F(DoctorTest, TheConfiguredDevicesAreLookedForByName) {
  tuned();
  AppConfig c;
  c.robot_interface = RobotInterfaceKind::kCanopen;
  c.canopen.interface = "can1";
  c.camera.kind = CameraKind::kV4l2;
  c.camera.v4l2.device = "/dev/video7";
  c.trigger.kind = TriggerKind::kGpiod;
  c.trigger.gpiod.chip = "gpiochip3";
  DoctorReport r = doctor(c, service_rights());
  EXPECT_EQ(find(r, "device.can").level, CheckLevel::kFail);
  EXPECT_THAT(find(r, "device.can").detail, HasSubstr("'can1' does not exist"));
  EXPECT_EQ(find(r, "device.v4l2").level, CheckLevel::kFail);
  EXPECT_THAT(find(r, "device.v4l2").detail, HasSubstr("/dev/video7"));
  EXPECT_EQ(find(r, "device.gpio").level, CheckLevel::kFail);
  EXPECT_THAT(find(r, "device.gpio").detail, HasSubstr("gpiochip3"));
  put("sys/class/net/can1/flags", "0x1002");  // IFF_UP clear
  EXPECT_THAT(find(doctor(c, service_rights()), "device.can").detail, HasSubstr("is down"));
  put("sys/class/net/can1/flags", "0x40c1");
  EXPECT_EQ(find(doctor(c, service_rights()), "device.can").level, CheckLevel::kPass);
}

TEST_F(DoctorTest, TheCanBusMustRunAtTheDrivesBitRateAndAVcanHasNone) {
  tuned();
  put("sys/class/net/can0/flags", "0x40c1");
  AppConfig c;
  c.robot_interface = RobotInterfaceKind::kCanopen;
  c.canopen.interface = "can0";
  c.canopen.bitrate = 1000000;
  const auto with_link = [&](std::optional<CanLink> link) {
    DoctorOptions o = options();
    o.can_link_of = [link](const std::string& name) {
      return name == "can0" ? link : std::nullopt;
    };
    return find(run_doctor(c, o, service_rights()), "device.can");
  };
  const DoctorCheck slow = with_link(CanLink{"can", 500000U});
  EXPECT_EQ(slow.level, CheckLevel::kFail);
  EXPECT_THAT(slow.detail, HasSubstr("up at 500000 bit/s, the drives at 1000000 bit/s"));
  EXPECT_THAT(slow.fix, HasSubstr("ip link set can0 up type can bitrate 1000000"));
  EXPECT_EQ(with_link(CanLink{"can", std::nullopt}).level, CheckLevel::kFail);
  EXPECT_EQ(with_link(CanLink{"can", 1000000U}).level, CheckLevel::kPass);
  const DoctorCheck vcan = with_link(CanLink{"vcan", std::nullopt});
  EXPECT_EQ(vcan.level, CheckLevel::kPass);
  EXPECT_THAT(vcan.detail, HasSubstr("virtual bus"));
  EXPECT_EQ(with_link(CanLink{"veth", std::nullopt}).level, CheckLevel::kFail);
  EXPECT_EQ(with_link(std::nullopt).level, CheckLevel::kWarn);  // netlink did not answer
}

TEST_F(DoctorTest, TheCameraAndTheTriggerAreOpenedAsTheLoopOpensThem) {
  // Character devices this user may open: the real /dev/null stands for both.
  AppConfig c;
  c.camera.kind = CameraKind::kV4l2;
  c.camera.v4l2.device = "/dev/null";
  c.trigger.kind = TriggerKind::kGpiod;
  c.trigger.gpiod.chip = "/dev/null";
  DoctorOptions o = options();
  o.root = "/";
  o.open_v4l2 = [](const AppConfig&) {
    return DeviceAnswer{false, "V4L2 device '/dev/null': 700x480 not offered (GREY 640x480)"};
  };
  o.open_gpio = [](const AppConfig&) {
    return DeviceAnswer{false, "GPIO chip '/dev/null' line 3: cannot request it as output"};
  };
  DoctorReport r = run_doctor(c, o, service_rights());
  EXPECT_EQ(find(r, "device.v4l2").level, CheckLevel::kFail);
  EXPECT_THAT(find(r, "device.v4l2").detail, HasSubstr("700x480 not offered"));
  EXPECT_THAT(find(r, "device.v4l2").fix, HasSubstr("v4l2-ctl -d /dev/null --list-formats-ext"));
  EXPECT_EQ(find(r, "device.gpio").level, CheckLevel::kFail);
  EXPECT_THAT(find(r, "device.gpio").fix, HasSubstr("gpioinfo /dev/null"));
  o.open_v4l2 = [](const AppConfig&) { return DeviceAnswer{true, "GREY 640x480"}; };
  o.open_gpio = [](const AppConfig&) { return DeviceAnswer{true, "line 0 requested"}; };
  r = run_doctor(c, o, service_rights());
  EXPECT_EQ(find(r, "device.v4l2").level, CheckLevel::kPass);
  EXPECT_THAT(find(r, "device.v4l2").detail, HasSubstr("GREY 640x480"));
  EXPECT_EQ(find(r, "device.gpio").level, CheckLevel::kPass);
  // The real drivers on /dev/null: neither a V4L2 device nor a GPIO chip, said by name.
  const DeviceAnswer v = open_v4l2_as_loop(c);
  EXPECT_FALSE(v.ok);
  EXPECT_THAT(v.text, HasSubstr("/dev/null"));
  const DeviceAnswer g = open_gpio_as_loop(c);
  EXPECT_FALSE(g.ok);
  EXPECT_THAT(g.text, HasSubstr("GPIO chip '/dev/null'"));
}

TEST_F(DoctorTest, TheGigeCameraIsAskedOnItsOwnInterfaceOnly) {
  tuned();
  AppConfig c;
  c.camera.kind = CameraKind::kAravis;
  c.camera.aravis.device = "192.168.20.10";
  DoctorOptions o = options();
  std::string route = "enp4s0";
  bool answers = true;
  int asked = 0;
  o.route_of = [&](const std::string& a) { return a == "192.168.20.10" ? route : std::string(); };
  o.ask_gige = [&](const std::string&, const std::string& nic) {
    ++asked;
    return answers ? DeviceAnswer{true, "Basler acA1300 answers on " + nic}
                   : DeviceAnswer{false, "camera '192.168.20.10' on enp4s0: timeout"};
  };
  // Not configured: discovery would broadcast on every interface; not asked.
  EXPECT_EQ(find(run_doctor(c, o, service_rights()), "device.gige").level, CheckLevel::kWarn);
  EXPECT_EQ(asked, 0);
  c.camera.aravis.interface = "enp4s0";
  EXPECT_EQ(find(run_doctor(c, o, service_rights()), "device.gige").level, CheckLevel::kPass);
  answers = false;
  EXPECT_EQ(find(run_doctor(c, o, service_rights()), "device.gige").level, CheckLevel::kFail);
  // Routed through another interface: failed before anything is sent.
  route = "enp3s0";
  asked = 0;
  const DoctorCheck other = find(run_doctor(c, o, service_rights()), "device.gige");
  EXPECT_EQ(other.level, CheckLevel::kFail);
  EXPECT_THAT(other.detail, HasSubstr("would leave through enp3s0, not enp4s0"));
  EXPECT_EQ(asked, 0);
}

TEST(DoctorSystem, TheRouteToLoopbackLeavesThroughLo) {
  EXPECT_EQ(route_interface("127.0.0.1"), "lo");
  EXPECT_EQ(route_interface("not an address"), "");
  EXPECT_FALSE(can_link("lt-none0").has_value());
  const std::optional<CanLink> lo = can_link("lo");
  ASSERT_TRUE(lo.has_value());  // netlink answers for a link that exists: not a CAN one
  EXPECT_FALSE(lo->bitrate.has_value());
}

TEST(DoctorProbe, TheLatencyProbeWakesOnThePeriodAndReportsIt) {
  rt::ExecutiveConfig e;
  e.period = std::chrono::milliseconds(4);
  e.priority = 0;  // no RT rights needed to run the probe; no timing is judged here
  const LatencyProbe p = probe_latency(e, std::chrono::milliseconds(100));
  EXPECT_EQ(p.wakeups, 25);
  EXPECT_GE(p.max_us, p.p99_us);
  EXPECT_GE(p.p99_us, 0.0);
  EXPECT_FALSE(p.sched_fifo);
}

TEST(DoctorText, EveryFindingIsPrintedWithItsFixAndTheJsonCarriesTheVerdict) {
  DoctorReport r;
  r.checks.push_back({"kernel.preempt_rt", CheckLevel::kFail, "not RT", "install it"});
  r.checks.push_back({"cpu.governor", CheckLevel::kPass, "performance", ""});
  std::ostringstream text;
  print_doctor_text(text, r);
  EXPECT_THAT(text.str(), HasSubstr("FAIL  kernel.preempt_rt"));
  EXPECT_THAT(text.str(), HasSubstr("fix: install it"));
  EXPECT_THAT(text.str(), HasSubstr("1 PASS, 0 WARN, 1 FAIL"));
  std::ostringstream json;
  print_doctor_json(json, r);
  EXPECT_THAT(json.str(), HasSubstr("\"ok\":false"));
}

}  // namespace
}  // namespace linetrack::firmware

namespace linetrack::firmware {
namespace {

class DoctorRsiTest : public DoctorTest {
 protected:
  DoctorReport doctor_rsi(const std::string& nic, std::optional<std::uint32_t> usecs) {
    AppConfig c;
    c.robot_interface = RobotInterfaceKind::kRsi;
    c.rsi.config_file = "linetrack_axis_corrections.xml";
    c.rsi.robot.listen_address = "192.168.10.5";
    c.executive.cpu = 2;
    DoctorOptions o;
    o.root = root_.string();
    o.probe = std::chrono::nanoseconds(0);
    o.interface_of = [nic](const std::string& address) {
      return address == "192.168.10.5" ? nic : std::string();
    };
    o.rx_coalesce_usecs = [usecs](const std::string&) { return usecs; };
    return run_doctor(c, o, service_rights());
  }
};

TEST_F(DoctorRsiTest, NoInterfaceHoldingTheRsiAddressFailsWithTheFix) {
  const DoctorReport r = doctor_rsi("", 0U);
  const DoctorCheck& d = find(r, "device.rsi");
  EXPECT_EQ(d.level, CheckLevel::kFail);
  EXPECT_THAT(d.detail, HasSubstr("no interface holds 192.168.10.5"));
  EXPECT_THAT(d.fix, HasSubstr("ip addr add 192.168.10.5/24"));
  EXPECT_FALSE(r.ok());
}

TEST_F(DoctorRsiTest, TheNicsIrqOnTheLoopCpuAndCoalescingAreFoundAndFixed) {
  put("sys/class/net/enp3s0/operstate", "up");
  put("proc/interrupts",
      "           CPU0       CPU1\n"
      "  16:         12          0  IR-IO-APIC   16-fasteoi   ehci_hcd\n"
      " 131:       4711          0  IR-PCI-MSI 524288-edge      enp3s0-TxRx-0\n");
  put("proc/irq/131/smp_affinity_list", "0-3");  // may run on the loop's CPU 2
  const DoctorReport bad = doctor_rsi("enp3s0", 3U);
  EXPECT_EQ(find(bad, "device.rsi").level, CheckLevel::kPass);
  const DoctorCheck& irq = find(bad, "device.rsi_irq");
  EXPECT_EQ(irq.level, CheckLevel::kWarn);
  EXPECT_THAT(irq.detail, HasSubstr("IRQ 131 (0-3) of enp3s0 may run on loop.cpu 2"));
  EXPECT_THAT(irq.fix, HasSubstr("chrt -f -p 81"));
  const DoctorCheck& co = find(bad, "device.rsi_coalescing");
  EXPECT_EQ(co.level, CheckLevel::kWarn);
  EXPECT_THAT(co.fix, HasSubstr("ethtool -C enp3s0 rx-usecs 0"));
  // Fixed as told: both pass.
  put("proc/irq/131/smp_affinity_list", "0-1");
  const DoctorReport good = doctor_rsi("enp3s0", 0U);
  EXPECT_EQ(find(good, "device.rsi_irq").level, CheckLevel::kPass);
  EXPECT_EQ(find(good, "device.rsi_coalescing").level, CheckLevel::kPass);
  // A link that is down fails.
  put("sys/class/net/enp3s0/operstate", "down");
  EXPECT_EQ(find(doctor_rsi("enp3s0", 0U), "device.rsi").level, CheckLevel::kFail);
}

TEST_F(DoctorRsiTest, TheSimulatorOnLoopbackPasses) {
  const DoctorReport r = doctor_rsi("lo", std::nullopt);
  EXPECT_EQ(find(r, "device.rsi").level, CheckLevel::kPass);
  EXPECT_THAT(find(r, "device.rsi").detail, HasSubstr("loopback"));
}

TEST(DoctorSystem, LoopbackHoldsTheLoopbackAddress) {
  // The real lookup on this host: 127.0.0.1 is on lo wherever the loopback is up.
  EXPECT_EQ(interface_holding("127.0.0.1"), "lo");
  EXPECT_EQ(interface_holding("not an address"), "");
}

}  // namespace
}  // namespace linetrack::firmware
