#include "linetrack/rt/executive.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <functional>
#include <random>
#include <vector>

#include "linetrack/rt/loop_clock.hpp"
#include "linetrack/rt/timing.hpp"

namespace linetrack::rt {
namespace {

using std::chrono::microseconds;
using std::chrono::nanoseconds;

/// A body on a virtual clock: records its wake-ups and stop requests, spends a scripted compute
/// time per tick; once asked to stop it returns kStop after `stop_cycles` cycles (< 0: never).
class ScriptedBody final : public CycleBody {
 public:
  ScriptedBody(VirtualClock& clock, std::int64_t stop_after)
      : clock_(clock), stop_after_(stop_after) {}
  CycleAction cycle_rt(std::int64_t tick, StopRequest stop) noexcept override {
    ticks.push_back(tick);
    wakes.push_back(clock_.now_rt());
    requests.push_back(stop);
    clock_.advance(compute(tick));
    if (stop != StopRequest::kNone && stop_cycles >= 0 && ++stopping > stop_cycles) {
      return CycleAction::kStop;
    }
    return static_cast<std::int64_t>(ticks.size()) >= stop_after_ ? CycleAction::kStop
                                                                  : CycleAction::kContinue;
  }
  std::function<nanoseconds(std::int64_t)> compute = [](std::int64_t) { return nanoseconds(0); };
  std::vector<std::int64_t> ticks;
  std::vector<nanoseconds> wakes;
  std::vector<StopRequest> requests;
  std::int64_t stop_cycles = 0;
  std::int64_t stopping = 0;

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
  body.stop_cycles = 0;  // at rest at once: returns kStop in its first stop cycle
  // Two isolated overruns are tolerated; from tick 100 on every cycle is too slow.
  body.compute = [](std::int64_t t) {
    return (t == 10 || t == 20 || t >= 100) ? microseconds(1200) : microseconds(200);
  };
  EXPECT_EQ(ex.run(body, nullptr, nullptr), ExecutiveResult::kFault);
  EXPECT_EQ(ex.stats().overruns, 5U);
  EXPECT_EQ(ex.stats().max_consecutive_overruns, 3U);
  EXPECT_EQ(ex.stats().fault_stop_cycles, 1U);
  EXPECT_TRUE(ex.stats().fault_stop_completed);
  EXPECT_LT(body.ticks.back(), 110);
  EXPECT_GE(ex.stats().fault_tick, 100);
  EXPECT_LT(ex.stats().fault_tick, 110);
}

TEST(Executive, OverrunFaultGivesTheBodyStopCyclesBeforeItReportsTheFault) {
  // The policy faults at the third overrun in a row; the body must then get cycles with the
  // reason kOverrunFault (to brake the robot) until it says it is at rest, and only then does
  // run() report the fault. Returning at once left the robot with a moving setpoint.
  VirtualClock clock;
  ExecutiveConfig cfg;
  cfg.period = microseconds(1000);
  cfg.overrun_policy = OverrunPolicy::kFault;
  cfg.max_consecutive_overruns = 3;
  Executive ex(cfg, clock);
  ScriptedBody body(clock, 100000);
  body.stop_cycles = 20;  // braking takes 20 cycles, then kStop
  // Ticks 50, 52, 54 are slow (1.5 periods each: a slot is skipped after each), the third
  // faults; the stop cycles are fast again.
  body.compute = [](std::int64_t t) {
    return t >= 50 && t <= 54 ? microseconds(1500) : microseconds(200);
  };
  EXPECT_EQ(ex.run(body, nullptr, nullptr), ExecutiveResult::kFault);
  const ExecutiveStats& st = ex.stats();
  EXPECT_EQ(st.fault_tick, 54);
  EXPECT_TRUE(st.fault_stop_completed);
  EXPECT_EQ(st.fault_stop_cycles, 21U);
  // Every cycle after the faulting one had the reason, none before.
  const auto fault_at = std::find(body.ticks.begin(), body.ticks.end(), st.fault_tick);
  ASSERT_NE(fault_at, body.ticks.end());
  const auto i = static_cast<std::size_t>(fault_at - body.ticks.begin());
  for (std::size_t c = 0; c < body.requests.size(); ++c) {
    EXPECT_EQ(body.requests[c], c > i ? StopRequest::kOverrunFault : StopRequest::kNone)
        << "cycle " << c << " tick " << body.ticks[c];
  }
  EXPECT_EQ(body.requests.size(), i + 1 + 21);
  // The stop cycles stay on the grid.
  for (std::size_t c = 0; c < body.ticks.size(); ++c) {
    EXPECT_EQ(body.wakes[c], ex.start() + body.ticks[c] * cfg.period);
  }
}

TEST(Executive, OverrunFaultStopIsBoundedForABodyThatNeverStops) {
  VirtualClock clock;
  ExecutiveConfig cfg;
  cfg.period = microseconds(1000);
  cfg.overrun_policy = OverrunPolicy::kFault;
  cfg.max_consecutive_overruns = 1;
  cfg.fault_stop_time = std::chrono::milliseconds(50);
  Executive ex(cfg, clock);
  ScriptedBody body(clock, 100000);
  body.stop_cycles = -1;  // ignores the stop request
  body.compute = [](std::int64_t t) { return t == 30 ? microseconds(1500) : microseconds(200); };
  EXPECT_EQ(ex.run(body, nullptr, nullptr), ExecutiveResult::kFault);
  EXPECT_EQ(ex.stats().fault_tick, 30);
  EXPECT_FALSE(ex.stats().fault_stop_completed);
  // Slot 31 had begun when tick 30 ended: the stop cycles are slots 32 .. 30 + 50.
  EXPECT_EQ(body.ticks.back(), 80);
  EXPECT_EQ(ex.stats().fault_stop_cycles, 49U);
}

TEST(Executive, ContinuePolicyNeverAsksForAStop) {
  VirtualClock clock;
  ExecutiveConfig cfg;
  cfg.period = microseconds(1000);
  cfg.overrun_policy = OverrunPolicy::kContinue;
  cfg.max_consecutive_overruns = 1;
  Executive ex(cfg, clock);
  ScriptedBody body(clock, 200);
  body.compute = [](std::int64_t t) { return t >= 50 ? microseconds(1500) : microseconds(200); };
  EXPECT_EQ(ex.run(body, nullptr, nullptr), ExecutiveResult::kStopped);
  EXPECT_EQ(std::count(body.requests.begin(), body.requests.end(), StopRequest::kNone), 200);
  EXPECT_EQ(ex.stats().fault_tick, -1);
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
    CycleAction cycle_rt(std::int64_t tick, StopRequest request) noexcept override {
      if (tick == 10) {
        stop->store(true);
      }
      if (request != StopRequest::kNone) {
        EXPECT_EQ(request, StopRequest::kSignal);
      }
      if (request != StopRequest::kNone && ++seen == 3) {  // a controlled stop takes a few cycles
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
/// The robot as the clock master: scripted wakes on the virtual clock.
class ScriptedSource final : public drivers::CycleSource {
 public:
  ScriptedSource(VirtualClock& clock, std::vector<drivers::CycleWake> wakes)
      : clock_(clock), wakes_(std::move(wakes)) {}
  drivers::CycleWake wait_cycle_rt() noexcept override {
    const drivers::CycleWake w = wakes_.at(std::min(next_++, wakes_.size() - 1));
    clock_.sleep_until_rt(w.start);  // the packet arrives at its start
    return w;
  }
  [[nodiscard]] drivers::CycleGrid cycle_grid() const noexcept override {
    return drivers::CycleGrid{wakes_.front().start, std::chrono::microseconds(4000), 0.0};
  }

 private:
  VirtualClock& clock_;
  std::vector<drivers::CycleWake> wakes_;
  std::size_t next_ = 0;
};

TEST(Executive, ClockedByTheRobotTheTickIsTheRobotsAndAJumpCountsAsSkippedSlots) {
  VirtualClock clock(nanoseconds(1'000'000'000));
  ExecutiveConfig cfg;
  cfg.period = microseconds(4000);
  Executive ex(cfg, clock);
  const nanoseconds t0(2'000'000'000);
  auto at = [&](std::int64_t k) { return t0 + k * cfg.period; };
  // The robot's cycles 100.. (its own numbering); 104 never came (103 -> 105); 107 ran without
  // the packet (not arrived); 109 made the body compute for 1.5 periods (an overrun).
  ScriptedSource source(clock, {{100, at(100), true},
                                {101, at(101), true},
                                {102, at(102), true},
                                {103, at(103), true},
                                {105, at(105), true},
                                {106, at(106), true},
                                {107, at(107), false},
                                {108, at(108), true},
                                {109, at(109), true},
                                {110, at(110), true}});
  ex.set_cycle_source(&source);
  ScriptedBody body(clock, 10);
  body.compute = [&](std::int64_t tick) {
    return tick == 9 ? microseconds(6000) : microseconds(100);
  };
  EXPECT_EQ(ex.run(body, nullptr, nullptr), ExecutiveResult::kStopped);
  EXPECT_EQ(body.ticks, (std::vector<std::int64_t>{0, 1, 2, 3, 5, 6, 7, 8, 9, 10}));
  EXPECT_EQ(ex.start(), at(100));  // slot 0 is the robot's first cycle
  EXPECT_EQ(ex.stats().skipped_slots, 1u);
  EXPECT_EQ(ex.source_misses(), 1u);
  EXPECT_EQ(ex.stats().overruns, 1u);
  // Every cycle woke when its packet came, not on a grid of the executive's own.
  for (std::size_t i = 0; i < body.ticks.size(); ++i) {
    if (body.ticks[i] != 10) {
      EXPECT_EQ(body.wakes[i], at(100 + body.ticks[i])) << i;
    }
  }
}

}  // namespace linetrack::rt
