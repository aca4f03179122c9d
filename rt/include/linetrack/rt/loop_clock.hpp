#pragma once
/// @file
/// The clock the executive schedules on: CLOCK_MONOTONIC with absolute sleeps on the wall clock,
/// or a virtual clock for tests and simulation (time advances only when told).

#include <chrono>

namespace linetrack::rt {

class LoopClock {
 public:
  virtual ~LoopClock() = default;
  /// Current time on this clock. RT-safe.
  virtual std::chrono::nanoseconds now_rt() noexcept = 0;
  /// Sleeps until @p deadline (absolute); returns at once if it has passed. RT-safe: the only
  /// blocking call of the loop besides its driver I/O.
  virtual void sleep_until_rt(std::chrono::nanoseconds deadline) noexcept = 0;
};

/// CLOCK_MONOTONIC, clock_nanosleep(TIMER_ABSTIME).
class MonotonicClock final : public LoopClock {
 public:
  std::chrono::nanoseconds now_rt() noexcept override;
  void sleep_until_rt(std::chrono::nanoseconds deadline) noexcept override;
};

/// Time moves only by sleep_until_rt() (jumps to the deadline) and advance() (work done).
class VirtualClock final : public LoopClock {
 public:
  explicit VirtualClock(std::chrono::nanoseconds start = std::chrono::nanoseconds(0))
      : now_(start) {}
  std::chrono::nanoseconds now_rt() noexcept override { return now_; }
  void sleep_until_rt(std::chrono::nanoseconds deadline) noexcept override {
    if (deadline > now_) {
      now_ = deadline;
    }
  }
  /// Models compute time (or a wake-up latency) of @p d.
  void advance(std::chrono::nanoseconds d) noexcept { now_ += d; }

 private:
  std::chrono::nanoseconds now_;
};

}  // namespace linetrack::rt
