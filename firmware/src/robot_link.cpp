#include "robot_link.hpp"

#include <vector>

#include "linetrack/firmware/config_reader.hpp"

namespace linetrack::firmware {

drivers::RobotInterface* RobotLink::robot() const noexcept {
  if (rsi) {
    return rsi.get();
  }
  return master.get();
}

drivers::CycleSource* RobotLink::cycle_source() const noexcept { return rsi.get(); }

void RobotLink::finish() {
  if (finished_) {
    return;
  }
  finished_ = true;
  if (master) {
    master->shutdown();
  }
  if (rsi) {
    rsi->finish();
  }
}

bool RobotLink::park() {
  if (finished_) {
    return false;
  }
  if (rsi) {
    return rsi->park();
  }
  return master == nullptr;  // the simulated cell: nothing to keep alive
}

std::string RobotLink::fault_text() const {
  if (master) {
    return master->fault_text();
  }
  if (rsi) {
    return rsi->fault_text();
  }
  return {};
}

std::unique_ptr<RobotLink> open_robot_link(const AppConfig& config, const std::string& command,
                                           bool realtime) {
  auto link = std::make_unique<RobotLink>();
  if (config.robot_interface == RobotInterfaceKind::kCanopen) {
    if (!realtime) {
      throw ConfigError(config.file + ": robot.interface: canopen drives real time: use " +
                        command + " --realtime");
    }
    if (command == "experiment") {
      // Between two loops nothing would send SYNC: the drives' setpoint-loss reaction and the
      // heartbeat supervision would see a dead master (not built: park() for the master).
      throw ConfigError(config.file +
                        ": robot.interface: canopen: experiment table1 runs many loops in a row, "
                        "which only the rsi and sim interfaces support");
    }
    namespace co = drivers::canopen;
    std::vector<drivers::can::CanFilter> filters;
    for (const std::uint8_t n : config.canopen.master.node_ids) {
      for (const std::uint32_t base :
           {co::kTpdo1Base, co::kTpdo2Base, co::kEmcyBase, co::kHeartbeatBase, co::kSdoTxBase}) {
        filters.push_back({base + n, 0x7FF});
      }
    }
    link->can_bus = std::make_unique<drivers::can::SocketCanBus>(config.canopen.interface, filters);
    link->master =
        std::make_unique<co::Cia402Master>(*link->can_bus, link->can_clock, config.canopen.master);
    link->master->start();
  } else if (config.robot_interface == RobotInterfaceKind::kRsi) {
    if (!realtime) {
      throw ConfigError(config.file + ": robot.interface: rsi is clocked by the robot: use " +
                        command + " --realtime");
    }
    link->rsi = std::make_unique<drivers::rsi::RsiRobot>(config.rsi.robot);
    link->rsi->start();
  }
  return link;
}

}  // namespace linetrack::firmware
