// linetrack-robotsim: a KUKA robot controller behind RSI, the peer of `linetrack run` with
// robot.interface: rsi (tests, a desk without a robot). The arm's dynamics, start pose, limits,
// the ethernet file and the correction mode come from the same configuration file. Loopback
// only.
#include <CLI/CLI.hpp>
#include <atomic>
#include <csignal>
#include <iostream>

#include "linetrack/drivers/rsi/controller_sim.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "peer_process.hpp"

namespace {
std::atomic<bool> g_stop{false};
extern "C" void on_signal(int /*signal*/) { g_stop.store(true); }
}  // namespace

int main(int argc, char** argv) {
  namespace rsi = linetrack::drivers::rsi;
  using namespace linetrack::firmware;
  CLI::App app{"linetrack-robotsim: a robot controller behind KUKA RSI, on loopback"};
  app.set_version_flag("--version", std::string("linetrack-robotsim ") + LINETRACK_VERSION_TEXT);
  std::string config_file;
  std::vector<std::string> overrides;
  rsi::ControllerFaults f;
  double drift_ppm = 0.0;
  int timeout = 100;
  std::string timeout_rule = "cumulative";
  std::int64_t cycles = -1;
  int priority = 0;
  std::vector<std::int64_t> drop;
  std::vector<double> delay;
  std::vector<double> stall;
  app.add_option("-c,--config", config_file, "cell configuration (YAML)")->required();
  app.add_option("--set", overrides, "override a key: key.path=value");
  app.add_option("--drop", drop, "FROM COUNT: drop robot packets FROM.. (COUNT -1: for good)")
      ->expected(2);
  app.add_option("--delay", delay, "AT MS: packet AT leaves MS late")->expected(2);
  app.add_option("--duplicate", f.duplicate_at, "AT: packet AT is sent twice");
  app.add_option("--reorder", f.reorder_at, "AT: packets AT and AT+1 leave swapped");
  app.add_option("--garbage", f.garbage_at, "AT: a malformed datagram before packet AT");
  app.add_option("--oversize", f.oversize_at, "AT: an oversize datagram before packet AT");
  app.add_option("--stall", stall, "AT MS: the controller stalls MS at cycle AT")->expected(2);
  double reply_window_ms = 0.0;
  app.add_option("--reply-window", reply_window_ms,
                 "MS: replies later than this after their packet count as late (default: until "
                 "the next cycle)")
      ->check(CLI::Range(0.0, 1000.0));
  app.add_option("--drift-ppm", drift_ppm, "the controller's clock against CLOCK_MONOTONIC")
      ->check(CLI::Range(-1000.0, 1000.0));
  app.add_option("--timeout", timeout, "late replies until RSI stops (ETHERNET Timeout)")
      ->check(CLI::Range(1, 100000));
  app.add_option("--timeout-rule", timeout_rule, "cumulative or consecutive")
      ->check(CLI::IsMember({"cumulative", "consecutive"}));
  app.add_option("--cycles", cycles, "stop after this many cycles (default: until signalled)");
  app.add_option("--priority", priority, "SCHED_FIFO priority (0: normal scheduling)")
      ->check(CLI::Range(0, 99));
  CLI11_PARSE(app, argc, argv);
  try {
    std::vector<std::string> o = overrides;
    o.emplace_back("robot.interface=rsi");  // the ethernet file and the mode are checked
    const AppConfig c = load_app_config(config_file, o);
    rsi::ControllerSimConfig sc;
    sc.ethernet = c.rsi.robot.ethernet;
    sc.mode = c.rsi.robot.mode;
    sc.cycle = c.cycle.period;
    sc.drift_ppm = drift_ppm;
    sc.timeout = timeout;
    sc.timeout_rule = timeout_rule == "consecutive" ? rsi::TimeoutRule::kConsecutive
                                                    : rsi::TimeoutRule::kCumulative;
    sc.correction_element = c.rsi.robot.correction_element;
    sc.stop_tag = c.rsi.robot.stop_tag;
    sc.axis_sign = c.rsi.robot.axis_sign;
    sc.axis_offset_deg = c.rsi.robot.axis_offset_deg;
    sc.substeps = c.sim.substeps;
    sc.arm_model = c.sim.arm_model;  // the same arm as the cell's (sim.robot.model)
    sc.mujoco = c.sim.mujoco;
    const linetrack::control::JointVector q0 = start_joints(c);
    for (std::size_t j = 0; j < 6; ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      sc.dynamics[j] = c.sim.joints[j];
      sc.initial_rad[j] = q0[i];
      sc.velocity_max[j] = c.sim.limits.velocity_max[i];
      sc.acceleration_max[j] = c.sim.limits.acceleration_max[i];
    }
    if (drop.size() == 2) {
      f.drop_from = drop[0];
      f.drop_count = drop[1];
    }
    if (delay.size() == 2) {
      f.delay_at = static_cast<std::int64_t>(delay[0]);
      f.delay = std::chrono::nanoseconds(static_cast<std::int64_t>(delay[1] * 1e6));
    }
    if (stall.size() == 2) {
      f.stall_at = static_cast<std::int64_t>(stall[0]);
      f.stall = std::chrono::nanoseconds(static_cast<std::int64_t>(stall[1] * 1e6));
    }
    f.reply_window = std::chrono::nanoseconds(static_cast<std::int64_t>(reply_window_ms * 1e6));
    sc.faults = f;
    rsi::ControllerSim sim(sc);
    install_stop_handler(on_signal);
    set_fifo_priority(priority, "linetrack-robotsim");
    std::cerr << "linetrack-robotsim: RSI " << rsi::to_string(sc.mode)
              << " to 127.0.0.1:" << sc.ethernet.port << ", " << sc.cycle.count() / 1'000'000
              << " ms cycle\n";
    sim.run(g_stop, cycles);
    // One line for tests and scripts.
    std::cerr << sim.report() << "\n";
    return 0;
  } catch (const ConfigError& e) {
    std::cerr << "linetrack-robotsim: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "linetrack-robotsim: error: " << e.what() << "\n";
    return 1;
  }
}
