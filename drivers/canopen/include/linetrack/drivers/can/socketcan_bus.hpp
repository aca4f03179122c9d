#pragma once
/// @file
/// CanBus over a Linux SocketCAN raw socket (e.g. vcan0 or can0). Receive filters admit only the
/// identifiers given at construction, plus every error frame class (CAN_ERR_MASK), so bus-off
/// and controller problems reach the master. Frames are stamped at reception on
/// CLOCK_MONOTONIC by this driver (SocketCAN's own SO_TIMESTAMP is CLOCK_REALTIME).

#include <cstdint>
#include <string>
#include <vector>

#include "linetrack/drivers/can/can_bus.hpp"

namespace linetrack::drivers::can {

/// An identifier (or range) to admit: frames with (id & mask) == (value & mask).
struct CanFilter {
  std::uint32_t value = 0;
  std::uint32_t mask = 0x7FF;
};

class SocketCanBus final : public CanBus {
 public:
  /// Setup: opens and binds the socket. Throws std::runtime_error naming the interface.
  SocketCanBus(const std::string& interface, const std::vector<CanFilter>& filters);
  ~SocketCanBus() override;
  SocketCanBus(const SocketCanBus&) = delete;
  SocketCanBus& operator=(const SocketCanBus&) = delete;

  bool send_rt(const CanFrame& frame) noexcept override;
  bool receive_rt(CanFrame& frame, std::chrono::nanoseconds timeout) noexcept override;
  [[nodiscard]] bool link_down() const noexcept override { return down_; }

 private:
  int fd_ = -1;
  std::string interface_;
  bool down_ = false;
};

}  // namespace linetrack::drivers::can
