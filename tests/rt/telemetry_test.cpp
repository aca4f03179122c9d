// The telemetry thread logs the loop's events rate-limited: an event that comes every cycle
// gives one line per interval, and every one is either logged or counted as left out.
#include "linetrack/rt/telemetry.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <thread>

namespace linetrack::rt {
namespace {

TEST(Telemetry, EventsOfEveryCycleAreLoggedRateLimitedAndCounted) {
  // An hour-long rate limit: within this test only the first of each kind is written.
  Telemetry t(std::chrono::milliseconds(1000), std::chrono::hours(1));
  t.start();
  for (std::int64_t k = 0; k < 200; ++k) {
    ASSERT_TRUE(t.log().try_push_rt(LogRecord{k, LogEvent::kRowsFailed, 3.0}));
    ASSERT_TRUE(t.timing().try_push_rt(
        TimingSample{k, std::chrono::microseconds(10), std::chrono::microseconds(50), k % 2 == 0}));
    if (k % 20 == 19) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));  // let the thread drain
    }
  }
  ASSERT_TRUE(t.log().try_push_rt(LogRecord{200, LogEvent::kStopped, 0.0}));
  t.stop();
  const TimingSummary& s = t.summary();
  const auto rows = static_cast<std::size_t>(LogEvent::kRowsFailed);
  const auto overrun = static_cast<std::size_t>(LogEvent::kOverrun);
  const auto stopped = static_cast<std::size_t>(LogEvent::kStopped);
  EXPECT_EQ(s.events_logged[rows], 1U);
  EXPECT_EQ(s.events_suppressed[rows], 199U);
  // Overruns are taken from the timing samples: every second cycle here.
  EXPECT_EQ(s.overruns, 100U);
  EXPECT_EQ(s.events_logged[overrun], 1U);
  EXPECT_EQ(s.events_suppressed[overrun], 99U);
  EXPECT_EQ(s.events_logged[stopped], 1U);  // once per run: never limited
}

TEST(Telemetry, WithoutARateLimitEveryEventIsLogged) {
  Telemetry t(std::chrono::milliseconds(1000), std::chrono::milliseconds(0));
  t.start();
  for (std::int64_t k = 0; k < 50; ++k) {
    ASSERT_TRUE(t.log().try_push_rt(LogRecord{k, LogEvent::kIkFailure, 0.0}));
  }
  t.stop();
  EXPECT_EQ(t.summary().events_logged[static_cast<std::size_t>(LogEvent::kIkFailure)], 50U);
}

}  // namespace
}  // namespace linetrack::rt
