#pragma once
/// @file
/// The hardware trigger on GPIO lines through libgpiod 1.6 (v1 API): a pulse on an output line
/// at each cycle's exposure instant, fired by a thread of its own (SCHED_FIFO, absolute sleeps
/// on CLOCK_MONOTONIC); optionally the camera's strobe on an input line as rising-edge events,
/// whose kernel stamps (CLOCK_MONOTONIC in the v1 uapi) a second thread hands on. Both reach
/// the loop through lock-free rings; the loop pairs them (EdgeAssociator).

#include <chrono>
#include <memory>
#include <stdexcept>
#include <string>

#include "linetrack/drivers/trigger/trigger.hpp"

namespace linetrack::drivers {

struct GpiodTriggerConfig {
  /// gpiochip by name ("gpiochip0"), path ("/dev/gpiochip0"), label or number.
  std::string chip;
  unsigned output_line = 0;
  std::chrono::nanoseconds pulse_width{std::chrono::milliseconds(1)};
  /// Pulse instant relative to the slot's start.
  std::chrono::nanoseconds offset{0};
  int strobe_line = -1;  ///< input line of the camera's strobe; -1: not wired
  std::chrono::nanoseconds strobe_window{std::chrono::milliseconds(10)};
  std::chrono::nanoseconds edge_delivery{std::chrono::milliseconds(5)};
  /// Without a strobe edge the exposure is the pulse plus this (the camera's datasheet).
  std::chrono::nanoseconds exposure_delay{0};
  int priority = 85;  ///< of the pulse thread; 0: normal scheduling
};

/// Set-up failures (chip or line missing, busy, no permission), naming chip and line.
class TriggerError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class GpiodTrigger final : public Trigger {
 public:
  /// Opens the chip and requests the lines (output low). Throws TriggerError.
  explicit GpiodTrigger(const GpiodTriggerConfig& config);
  ~GpiodTrigger() override;
  GpiodTrigger(const GpiodTrigger&) = delete;
  GpiodTrigger& operator=(const GpiodTrigger&) = delete;

  void start(const CycleGrid& grid, std::int64_t every) override;
  void follow_rt(const CycleGrid& grid) noexcept override;
  void stop() override;
  DriverStatus try_take_rt(TriggerEvent& event) noexcept override;
  [[nodiscard]] TriggerStats stats() const noexcept override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace linetrack::drivers
