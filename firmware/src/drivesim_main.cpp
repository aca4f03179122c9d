// linetrack-drivesim: six CiA 402 drives on a SocketCAN interface, the peer of
// `linetrack run` with robot.interface: canopen (tests, the emulated target, a desk without a
// robot). The arm's dynamics and start pose come from the same configuration file.
#include <CLI/CLI.hpp>
#include <atomic>
#include <csignal>
#include <iostream>
#include <sstream>

#include "linetrack/drivers/can/socketcan_bus.hpp"
#include "linetrack/drivers/canopen/drive_sim.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "peer_process.hpp"

namespace {
std::atomic<bool> g_stop{false};
extern "C" void on_signal(int /*signal*/) { g_stop.store(true); }

// "NODE,A[,B]" -> the 0-based joint of NODE and the numbers.
std::vector<std::uint64_t> parse_list(const std::string& s) {
  std::vector<std::uint64_t> v;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    v.push_back(std::stoull(item, nullptr, 0));
  }
  return v;
}
}  // namespace

int main(int argc, char** argv) {
  namespace co = linetrack::drivers::canopen;
  using namespace linetrack::firmware;
  CLI::App app{"linetrack-drivesim: six CiA 402 drives (CSP) on a CAN interface"};
  app.set_version_flag("--version", std::string("linetrack-drivesim ") + LINETRACK_VERSION_TEXT);
  std::string config_file;
  std::vector<std::string> overrides;
  std::string interface;
  std::vector<std::string> drop;
  std::vector<std::string> emcy;
  std::vector<std::string> fault;
  std::vector<std::string> heartbeat_off;
  app.add_option("-c,--config", config_file, "cell configuration (YAML)")->required();
  app.add_option("--set", overrides, "override a key: key.path=value");
  app.add_option("--can", interface, "CAN interface (default: robot.canopen.interface)");
  app.add_option("--drop-tpdo", drop, "NODE,FROM_SYNC,COUNT: drop TPDOs of a node");
  app.add_option("--emcy", emcy, "NODE,SYNC[,CODE]: send an EMCY and enter fault");
  app.add_option("--fault", fault, "NODE,SYNC: enter fault silently");
  app.add_option("--heartbeat-off", heartbeat_off, "NODE,SYNC: stop the heartbeat");
  double late_fraction = 0.5;
  app.add_option("--late-after", late_fraction,
                 "a reply later than this part of the period after its SYNC counts as late "
                 "(the master's TPDO deadline)")
      ->check(CLI::Range(0.01, 1.0));
  int priority = 0;
  app.add_option("--priority", priority, "SCHED_FIFO priority (0: normal scheduling)")
      ->check(CLI::Range(0, 99));
  CLI11_PARSE(app, argc, argv);
  try {
    const AppConfig c = load_app_config(config_file, overrides);
    co::DriveSimConfig dc;
    const linetrack::control::JointVector q0 = start_joints(c);
    for (std::size_t j = 0; j < 6; ++j) {
      dc.node_ids[j] = c.canopen.master.node_ids[j];
      dc.counts_per_rev[j] = c.canopen.master.counts_per_rev[j];
      dc.gear_ratio[j] = c.canopen.master.gear_ratio[j];
      dc.dynamics[j] = c.sim.joints[j];
      dc.initial_rad[j] = q0[static_cast<Eigen::Index>(j)];
    }
    dc.substeps = c.sim.substeps;
    dc.arm_model = c.sim.arm_model;  // the same arm as the cell's (sim.robot.model)
    dc.mujoco = c.sim.mujoco;
    // The master configures 0x6085 at start-up; this is the drives' value until then.
    dc.quick_stop_decel_rad_s2 = c.canopen.master.quick_stop_decel_rad_s2;
    for (std::size_t j = 0; j < 6; ++j) {
      dc.velocity_max[j] = c.sim.limits.velocity_max[static_cast<Eigen::Index>(j)];
      dc.acceleration_max[j] = c.sim.limits.acceleration_max[static_cast<Eigen::Index>(j)];
    }
    std::vector<linetrack::drivers::can::CanFilter> filters = {{co::kNmt, 0x7FF},
                                                               {co::kSync, 0x7FF}};
    for (const std::uint8_t n : dc.node_ids) {
      filters.push_back({co::kRpdo1Base + n, 0x7FF});
      filters.push_back({co::kSdoRxBase + n, 0x7FF});
    }
    linetrack::drivers::can::SocketCanBus bus(interface.empty() ? c.canopen.interface : interface,
                                              filters);
    // The synchronous window is judged on the same clock the kernel stamps are mapped into.
    const linetrack::drivers::can::MonotonicClock clock;
    co::DriveSimulator sim(bus, dc, &clock);
    auto joint_of = [&](std::uint64_t node) -> std::size_t {
      for (std::size_t j = 0; j < 6; ++j) {
        if (dc.node_ids[j] == node) {
          return j;
        }
      }
      throw std::runtime_error("no drive with node id " + std::to_string(node));
    };
    for (const auto& d : drop) {
      const auto v = parse_list(d);
      auto& f = sim.faults(joint_of(v.at(0)));
      f.drop_tpdo_from_sync = v.at(1);
      f.drop_tpdo_count = v.at(2);
    }
    for (const auto& e : emcy) {
      const auto v = parse_list(e);
      auto& f = sim.faults(joint_of(v.at(0)));
      f.emcy_at_sync = v.at(1);
      if (v.size() > 2) {
        f.emcy_code = static_cast<std::uint16_t>(v[2]);
      }
    }
    for (const auto& e : fault) {
      const auto v = parse_list(e);
      sim.faults(joint_of(v.at(0))).fault_at_sync = v.at(1);
    }
    for (const auto& e : heartbeat_off) {
      const auto v = parse_list(e);
      sim.faults(joint_of(v.at(0))).heartbeat_off_from_sync = v.at(1);
    }
    install_stop_handler(on_signal);
    set_fifo_priority(priority, "linetrack-drivesim");
    std::cerr << "linetrack-drivesim: six drives on "
              << (interface.empty() ? c.canopen.interface : interface) << "\n";
    // Replies later than --late-after (the master's TPDO deadline) after the SYNC's arrival (its
    // kernel stamp) are this simulator's own lateness (e.g. an emulator stall), not the master's:
    // counted and reported.
    const auto late_after = std::chrono::nanoseconds(
        static_cast<std::int64_t>(late_fraction * static_cast<double>(c.cycle.period.count())));
    std::uint64_t late_replies = 0;
    std::chrono::nanoseconds longest{0};
    while (!g_stop.load()) {
      linetrack::drivers::can::CanFrame f;
      if (bus.receive_rt(f, std::chrono::milliseconds(1))) {
        sim.handle(f);
        if (!f.error && f.id == co::kSync && sim.syncs() > 1) {
          const std::chrono::nanoseconds latency = clock.now() - f.stamp;
          late_replies += latency > late_after ? 1 : 0;
          longest = std::max(longest, latency);
        }
      }
      sim.poll(clock.now());
    }
    // One line for the target checker (tests/target/check_target.py parses it).
    std::cerr << "linetrack-drivesim: " << sim.syncs() << " SYNCs, " << sim.held_periods()
              << " periods without SYNC (" << sim.watched_periods()
              << " by the SYNC watch, the master silent), " << sim.missing_setpoints()
              << " drive periods without a setpoint (" << sim.extrapolated() << " extrapolated, "
              << sim.braked() << " braking), " << sim.setpoint_violations()
              << " setpoint limit violations, " << sim.reaction_violations()
              << " reaction limit violations, " << late_replies << " late replies (longest "
              << static_cast<double>(longest.count()) * 1e-6 << " ms after the SYNC), "
              << sim.tpdo_window_expired()
              << " drive SYNCs handled past their window (not answered), " << sim.tpdo_sent_late()
              << " TPDOs sent late, " << sim.rpdo_discarded()
              << " RPDOs discarded outside the window;";
    for (std::size_t j = 0; j < 6; ++j) {
      std::cerr << " node " << int(dc.node_ids[j]) << " " << co::to_string(sim.state(j)) << ";";
    }
    for (const std::string& v : sim.violation_log()) {
      std::cerr << " violation: " << v << ";";
    }
    std::cerr << "\n";
    return 0;
  } catch (const ConfigError& e) {
    std::cerr << "linetrack-drivesim: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "linetrack-drivesim: error: " << e.what() << "\n";
    return 1;
  }
}
