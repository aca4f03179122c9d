#pragma once
// The robot interface a command runs through (robot.interface): nothing for the simulated cell,
// the CiA 402 master on its SocketCAN bus, or the KUKA RSI driver. Opened (and started: the
// drives enabled, the RSI exchange running) before any loop starts, so that a bad interface
// fails the command before anything moves.
#include <memory>
#include <string>

#include "linetrack/drivers/can/socketcan_bus.hpp"
#include "linetrack/drivers/canopen/cia402_master.hpp"
#include "linetrack/drivers/cycle_source.hpp"
#include "linetrack/drivers/robot_interface.hpp"
#include "linetrack/drivers/rsi/rsi_robot.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {

struct RobotLink {
  std::unique_ptr<drivers::can::SocketCanBus> can_bus;
  drivers::can::MonotonicClock can_clock;  // the master's clock: outlives it
  std::unique_ptr<drivers::canopen::Cia402Master> master;
  std::unique_ptr<drivers::rsi::RsiRobot> rsi;

  /// The external robot (nullptr: the simulated cell's own).
  [[nodiscard]] drivers::RobotInterface* robot() const noexcept;
  /// What clocks the loop (the RSI controller), nullptr: the executive's own grid.
  [[nodiscard]] drivers::CycleSource* cycle_source() const noexcept;
  /// Between two loops of one command (the passes of `experiment table1` and the moves back to
  /// their start): RSI answers every packet with a hold until the next loop takes over. Call once
  /// the loop's thread ended. False: the session is over (a fault, or finished).
  bool park();
  /// Ends the robot's session: RSI answers the last packets with the stop flag, the CiA 402
  /// master shuts the drives down. Once; later calls do nothing.
  void finish();
  /// The interface's fault in words, empty: none.
  [[nodiscard]] std::string fault_text() const;

 private:
  bool finished_ = false;
};

/// Opens and starts config.robot_interface for @p command ("run", "identify", "calibrate",
/// "experiment"; experiment runs many loops in a row and needs RSI's park(), so canopen is
/// refused): both external interfaces drive real time (@p realtime must be set). Throws
/// ConfigError, RsiError or CanopenError naming what failed.
std::unique_ptr<RobotLink> open_robot_link(const AppConfig& config, const std::string& command,
                                           bool realtime);

}  // namespace linetrack::firmware
