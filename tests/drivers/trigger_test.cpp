// The trigger's pulse/strobe pairing (shared by the GPIO and the simulated trigger) and the
// simulated trigger's injected faults. The libgpiod driver itself runs in the emulated target
// against gpio-sim (tests/target), the host kernel having no GPIO.
#include "linetrack/drivers/trigger/trigger.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <vector>

#include "linetrack/drivers/trigger/sim_trigger.hpp"

namespace linetrack::drivers {
namespace {

using namespace std::chrono_literals;

class ManualClock final : public Clock {
 public:
  [[nodiscard]] std::chrono::nanoseconds now() const noexcept override { return t; }
  std::chrono::nanoseconds t{0};
};

EdgeAssociator::Config wired() { return EdgeAssociator::Config{true, 0ns, 10ms, 2ms}; }

TEST(EdgeAssociator, PairsEachPulseWithTheFirstEdgeInItsWindow) {
  EdgeAssociator a(wired());
  const std::chrono::nanoseconds t0 = 1s;
  a.add_pulse_rt(0, t0, t0 + 50us);
  a.add_pulse_rt(1, t0 + 20ms, t0 + 20ms + 40us);
  a.add_pulse_rt(2, t0 + 40ms, t0 + 40ms + 30us);
  a.add_edge_rt(t0 + 1500us);         // pulse 0
  a.add_edge_rt(t0 + 3ms);            // a second edge in pulse 0's window: extra
  a.add_edge_rt(t0 + 15ms);           // between windows: extra
  a.add_edge_rt(t0 + 40ms + 1600us);  // pulse 2; pulse 1 has none
  std::vector<TriggerEvent> got;
  TriggerEvent e;
  while (a.try_take_rt(t0 + 60ms, e)) {
    got.push_back(e);
  }
  ASSERT_EQ(got.size(), 3U);
  EXPECT_TRUE(got[0].has_strobe);
  EXPECT_EQ(got[0].strobe, t0 + 1500us);
  EXPECT_EQ(got[0].exposure(), t0 + 1500us);
  EXPECT_FALSE(got[1].has_strobe);
  EXPECT_EQ(got[1].exposure(), got[1].fired);  // without a strobe the pulse is the exposure
  EXPECT_TRUE(got[2].has_strobe);
  EXPECT_EQ(got[2].tick, 2);
  EXPECT_EQ(a.stats().associated, 2U);
  EXPECT_EQ(a.stats().missing_edges, 1U);
  EXPECT_EQ(a.stats().extra_edges, 2U);
}

TEST(EdgeAssociator, APulseIsCompleteOnlyOnceItsEdgeCannotStillArrive) {
  EdgeAssociator a(wired());
  a.add_pulse_rt(0, 0ns, 0ns);
  TriggerEvent e;
  EXPECT_FALSE(a.try_take_rt(5ms, e));   // window open
  EXPECT_FALSE(a.try_take_rt(11ms, e));  // closed, but an edge stamped inside may be in transit
  a.add_edge_rt(9ms);                    // ... and here it is
  ASSERT_TRUE(a.try_take_rt(11ms, e));
  EXPECT_EQ(e.strobe, 9ms);
  a.add_pulse_rt(1, 20ms, 20ms);
  EXPECT_FALSE(a.try_take_rt(31ms, e));
  ASSERT_TRUE(a.try_take_rt(32ms, e));  // window end + delivery: missing
  EXPECT_FALSE(e.has_strobe);
  EXPECT_EQ(a.stats().missing_edges, 1U);
}

TEST(EdgeAssociator, UnwiredStrobeCompletesAtOnceAndCountsEdgesAsExtra) {
  EdgeAssociator a(EdgeAssociator::Config{false, 0ns, 10ms, 2ms});
  a.add_pulse_rt(0, 0ns, 10us);
  a.add_edge_rt(1ms);
  TriggerEvent e;
  ASSERT_TRUE(a.try_take_rt(10us, e));
  EXPECT_FALSE(e.has_strobe);
  EXPECT_EQ(a.stats().extra_edges, 1U);
  EXPECT_EQ(a.stats().missing_edges, 0U);
}

TEST(EdgeAssociator, NobodyTakingTheEventsDropsTheOldestCounted) {
  EdgeAssociator a(EdgeAssociator::Config{false, 0ns, 10ms, 2ms});
  const std::int64_t n = EdgeAssociator::kCapacity + 5;
  for (std::int64_t k = 0; k < n; ++k) {
    a.add_pulse_rt(k, k * 20ms, k * 20ms);
  }
  EXPECT_EQ(a.stats().dropped, 5U);
  TriggerEvent e;
  ASSERT_TRUE(a.try_take_rt(n * 20ms, e));
  EXPECT_EQ(e.tick, 5);  // the newest kCapacity are kept
}

TEST(SimTrigger, FiresOnTheGridAndInjectsMissingAndExtraEdges) {
  ManualClock clock;
  SimTriggerConfig c;
  c.missing_every = 4;  // pulses 3, 7, ...
  c.extra_every = 5;    // after pulses 4, 9, ...
  c.strobe_delay = 1500us;
  c.strobe_jitter = 100us;
  SimTrigger t(c, clock);
  t.start(1s, 20ms);
  std::vector<TriggerEvent> got;
  for (int k = 0; k <= 12; ++k) {
    clock.t = 1s + k * 20ms + 10ms;  // polled mid-period, as the loop does
    TriggerEvent e;
    while (t.try_take_rt(e) == DriverStatus::kOk) {
      got.push_back(e);
    }
  }
  ASSERT_GE(got.size(), 12U);
  for (const TriggerEvent& e : got) {
    EXPECT_EQ(e.planned, 1s + e.tick * 20ms);
    EXPECT_EQ(e.fired, e.planned);
    if (e.tick % 4 == 3) {
      EXPECT_FALSE(e.has_strobe) << e.tick;
    } else {
      ASSERT_TRUE(e.has_strobe) << e.tick;
      EXPECT_GE(e.strobe - e.fired, 1400us);
      EXPECT_LE(e.strobe - e.fired, 1600us);
    }
  }
  EXPECT_EQ(t.stats().missing_edges, 3U);  // ticks 3, 7, 11
  EXPECT_GE(t.stats().extra_edges, 2U);    // after 4 and 9 (half a period later: no window)
  // Seeded: a second run gives the same stamps.
  ManualClock clock2;
  SimTrigger t2(c, clock2);
  t2.start(1s, 20ms);
  clock2.t = 1s + 12 * 20ms + 10ms;
  TriggerEvent e;
  ASSERT_EQ(t2.try_take_rt(e), DriverStatus::kOk);
  EXPECT_EQ(e.strobe, got[0].strobe);
}

}  // namespace
}  // namespace linetrack::drivers
