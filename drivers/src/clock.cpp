#include "linetrack/drivers/clock.hpp"

#include <time.h>

namespace linetrack::drivers {

std::chrono::nanoseconds MonotonicClock::now() const noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return std::chrono::seconds(ts.tv_sec) + std::chrono::nanoseconds(ts.tv_nsec);
}

}  // namespace linetrack::drivers
