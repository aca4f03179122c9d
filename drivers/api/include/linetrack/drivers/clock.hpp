#pragma once
/// @file
/// The drivers' time source: CLOCK_MONOTONIC in production, a manual clock in tests. Every
/// device clock (CAN receive stamps, GPIO edge stamps, camera stamps) is mapped into it.

#include <chrono>

namespace linetrack::drivers {

class Clock {
 public:
  virtual ~Clock() = default;
  /// Now on CLOCK_MONOTONIC (or the test's clock). RT-safe (vDSO, no syscall on x86-64).
  [[nodiscard]] virtual std::chrono::nanoseconds now() const noexcept = 0;
};

/// CLOCK_MONOTONIC.
class MonotonicClock final : public Clock {
 public:
  [[nodiscard]] std::chrono::nanoseconds now() const noexcept override;
};

/// Sleeps until @p deadline on CLOCK_MONOTONIC (absolute, resumed after signals): the drivers'
/// own threads (trigger pulses, software triggers) fire on the loop's grid with it.
void sleep_until_monotonic(std::chrono::nanoseconds deadline) noexcept;

}  // namespace linetrack::drivers
