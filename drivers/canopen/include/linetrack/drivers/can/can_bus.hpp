#pragma once
/// @file
/// A CAN bus as the CANopen master and the drive simulator see it: classic frames (11-bit ids,
/// up to 8 bytes), error frames, a receive with a timeout. Implemented over SocketCAN
/// (socketcan_bus.hpp); the tests use an in-process pair.

#include <array>
#include <chrono>
#include <cstdint>

#include "linetrack/drivers/clock.hpp"

namespace linetrack::drivers::can {

struct CanFrame {
  std::uint32_t id = 0;  ///< 11-bit identifier; for an error frame the CAN_ERR_* class bits
  std::uint8_t dlc = 0;
  std::array<std::uint8_t, 8> data{};
  bool error = false;  ///< an error frame from the controller (bus-off, error passive, ...)
  /// Reception time on CLOCK_MONOTONIC (the receiving side stamps it).
  std::chrono::nanoseconds stamp{0};
};

/// The CAN drivers' time source (CLOCK_MONOTONIC in production, a manual clock in tests).
using drivers::Clock;
using drivers::MonotonicClock;

class CanBus {
 public:
  virtual ~CanBus() = default;
  /// Queues @p frame for transmission; false when the interface refuses it (down, buffer
  /// full). RT-safe (one write syscall: the cycle's own driver I/O).
  virtual bool send_rt(const CanFrame& frame) noexcept = 0;
  /// The next received frame, waiting at most @p timeout (0: only what is there). False when
  /// none arrived in time. RT-safe (one poll + read).
  virtual bool receive_rt(CanFrame& frame, std::chrono::nanoseconds timeout) noexcept = 0;
  /// The interface went down or the controller reported bus-off since the last call.
  [[nodiscard]] virtual bool link_down() const noexcept = 0;
};

}  // namespace linetrack::drivers::can
