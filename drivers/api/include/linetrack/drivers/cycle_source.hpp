#pragma once
/// @file
/// A clock master outside the loop: a robot controller that sends its packet every
/// interpolation cycle (KUKA RSI). With one, the executive does not sleep on its own grid: a
/// cycle starts when the master's event arrives, and the tick is the master's.

#include <chrono>
#include <cstdint>

#include "linetrack/drivers/cycle_grid.hpp"

namespace linetrack::drivers {

struct CycleWake {
  /// The master's cycle number; strictly increasing from one wake to the next (a jump: cycles
  /// of the master the loop did not see).
  std::int64_t tick = 0;
  /// The cycle's start on CLOCK_MONOTONIC (the master's clock mapped into it).
  std::chrono::nanoseconds start{0};
  /// false: the master's event did not come within the bounded wait; the loop runs the cycle
  /// without it (its driver reports kNoData, then kFault after its limit).
  bool arrived = false;
};

class CycleSource {
 public:
  virtual ~CycleSource() = default;
  /// Waits for the master's next cycle, bounded (e.g. 1.5 cycles). RT-safe: the driver's own
  /// I/O is the only blocking call.
  virtual CycleWake wait_cycle_rt() noexcept = 0;
  /// The loop's slots on the master's clock as estimated now (slot 0: the first wake of this
  /// loop), e.g. for the camera trigger to fire in phase with the master. RT-safe.
  [[nodiscard]] virtual CycleGrid cycle_grid() const noexcept = 0;
};

}  // namespace linetrack::drivers
