#include "linetrack/rt/executive.hpp"

#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "linetrack/rt/loop_clock.hpp"
#include "linetrack/rt/timing.hpp"

namespace linetrack::rt {
namespace {

using std::chrono::microseconds;
using std::chrono::nanoseconds;

/// A body on a virtual clock: records its wake-ups, spends a scripted compute time per tick.
class ScriptedBody final : public CycleBody {
 public:
  ScriptedBody(VirtualClock& clock, std::int64_t stop_after)
      : clock_(clock), stop_after_(stop_after) {}
  CycleAction cycle_rt(std::int64_t tick, bool /*stop*/) noexcept override {
    ticks.push_back(tick);
    wakes.push_back(clock_.now_rt());
    clock_.advance(compute(tick));
    return static_cast<std::int64_t>(ticks.size()) >= stop_after_ ? CycleAction::kStop
                                                                  : CycleAction::kContinue;
  }
  std::function<nanoseconds(std::int64_t)> compute = [](std::int64_t) { return nanoseconds(0); };
  std::vector<std::int64_t> ticks;
  std::vector<nanoseconds> wakes;

 private:
  VirtualClock& clock_;
  std::int64_t stop_after_;
};

TEST(Executive, ScheduleDoesNotDriftOverALongRun) {
  // 10^6 cycles of 4 ms (over an hour of loop time) with random compute below the period: every
  // wake-up is exactly start + n x period, because sleeps are absolute.
  VirtualClock clock(nanoseconds(123'456'789));
  ExecutiveConfig cfg;
  cfg.period = microseconds(4000);
  Executive ex(cfg, clock);
  const std::int64_t n = 1'000'000;
  ScriptedBody body(clock, n);
  body.ticks.reserve(n);
  body.wakes.reserve(n);
  std::mt19937_64 rng(1);
  std::uniform_int_distribution<std::int64_t> us(0, 3900);
  body.compute = [&](std::int64_t) { return microseconds(us(rng)) + nanoseconds(us(rng) % 1000); };
  ASSERT_EQ(ex.run(body, nullptr, nullptr), ExecutiveResult::kStopped);
  ASSERT_EQ(body.wakes.size(), static_cast<std::size_t>(n));
  for (std::int64_t i = 0; i < n; ++i) {
    ASSERT_EQ(body.ticks[static_cast<std::size_t>(i)], i);
    ASSERT_EQ(body.wakes[static_cast<std::size_t>(i)], ex.start() + i * cfg.period)
        << "cycle " << i;
  }
  EXPECT_EQ(ex.stats().overruns, 0U);
}

TEST(Executive, OverrunIsCountedAndTheNextFreeSlotKeepsTheGrid) {
  VirtualClock clock;
  ExecutiveConfig cfg;
  cfg.period = microseconds(1000);
  cfg.overrun_policy = OverrunPolicy::kContinue;
  Executive ex(cfg, clock);
  ScriptedBody body(clock, 200);
  // Tick 50 takes 2.5 periods: slots 51 and 52 have begun by the time it ends.
  body.compute = [](std::int64_t t) { return t == 50 ? microseconds(2500) : microseconds(300); };
  TimingRing ring;
  ASSERT_EQ(ex.run(body, &ring, nullptr), ExecutiveResult::kStopped);
  EXPECT_EQ(ex.stats().overruns, 1U);
  EXPECT_EQ(ex.stats().skipped_slots, 2U);
  const auto it = std::find(body.ticks.begin(), body.ticks.end(), 50);
  ASSERT_NE(it, body.ticks.end());
  EXPECT_EQ(*(it + 1), 53);
  for (std::size_t i = 0; i < body.ticks.size(); ++i) {
    EXPECT_EQ(body.wakes[i], ex.start() + body.ticks[i] * cfg.period);
  }
  // The timing samples saw the overrun.
  TimingSample s;
  std::uint64_t overruns = 0;
  TimingHistogram compute;
  while (ring.try_pop(s)) {
    overruns += s.overrun ? 1 : 0;
    compute.record(s.compute);
  }
  EXPECT_EQ(overruns, 1U);
  EXPECT_EQ(compute.count(), 200U);
  EXPECT_NEAR(static_cast<double>(compute.max().count()), 2.5e6, 1.0);
}

TEST(Executive, FaultPolicyStopsAfterConsecutiveOverruns) {
  VirtualClock clock;
  ExecutiveConfig cfg;
  cfg.period = microseconds(1000);
  cfg.overrun_policy = OverrunPolicy::kFault;
  cfg.max_consecutive_overruns = 3;
  Executive ex(cfg, clock);
  ScriptedBody body(clock, 1000);
  // Two isolated overruns are tolerated; from tick 100 on every cycle is too slow.
  body.compute = [](std::int64_t t) {
    return (t == 10 || t == 20 || t >= 100) ? microseconds(1200) : microseconds(200);
  };
  EXPECT_EQ(ex.run(body, nullptr, nullptr), ExecutiveResult::kFault);
  EXPECT_EQ(ex.stats().overruns, 5U);
  EXPECT_EQ(ex.stats().max_consecutive_overruns, 3U);
  EXPECT_LT(body.ticks.back(), 110);
}

TEST(Executive, StopFlagReachesTheBody) {
  VirtualClock clock;
  ExecutiveConfig cfg;
  cfg.period = microseconds(1000);
  Executive ex(cfg, clock);
  std::atomic<bool> stop{false};
  struct Body final : CycleBody {
    std::atomic<bool>* stop;
    int seen = 0;
    std::int64_t stopped_at = -1;
    CycleAction cycle_rt(std::int64_t tick, bool stop_requested) noexcept override {
      if (tick == 10) {
        stop->store(true);
      }
      if (stop_requested && ++seen == 3) {  // a controlled stop takes a few cycles
        stopped_at = tick;
        return CycleAction::kStop;
      }
      return CycleAction::kContinue;
    }
  } body;
  body.stop = &stop;
  EXPECT_EQ(ex.run(body, nullptr, &stop), ExecutiveResult::kStopped);
  EXPECT_EQ(body.stopped_at, 13);
}

TEST(TimingHistogram, Percentiles) {
  TimingHistogram h;
  for (int i = 1; i <= 1000; ++i) {
    h.record(microseconds(i));
  }
  h.record(std::chrono::milliseconds(50));  // beyond the buckets: still the max
  EXPECT_EQ(h.count(), 1001U);
  EXPECT_NEAR(h.percentile_us(0.5), 501.0, 1.0);
  EXPECT_NEAR(h.percentile_us(0.99), 992.0, 1.0);
  EXPECT_DOUBLE_EQ(h.percentile_us(1.0), 50000.0);
  EXPECT_EQ(h.max(), std::chrono::milliseconds(50));
}

}  // namespace
}  // namespace linetrack::rt
