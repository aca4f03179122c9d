#include "linetrack/drivers/clock.hpp"

#include <time.h>

#include <cerrno>

namespace linetrack::drivers {

std::chrono::nanoseconds MonotonicClock::now() const noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return std::chrono::seconds(ts.tv_sec) + std::chrono::nanoseconds(ts.tv_nsec);
}

void sleep_until_monotonic(std::chrono::nanoseconds deadline) noexcept {
  const timespec ts{static_cast<time_t>(deadline.count() / 1'000'000'000),
                    static_cast<long>(deadline.count() % 1'000'000'000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

}  // namespace linetrack::drivers
