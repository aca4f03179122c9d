// The trigger's pulse/strobe pairing (shared by the GPIO and the simulated trigger) and the
// simulated trigger's injected faults. The libgpiod driver itself runs in the emulated target
// against gpio-sim (tests/target), the host kernel having no GPIO.
#include "linetrack/drivers/trigger/trigger.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <vector>

#include "linetrack/drivers/trigger/pulse_schedule.hpp"
#include "linetrack/drivers/trigger/pulse_tie.hpp"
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

TEST(EdgeAssociator, WithoutAStrobeTheExposureIsThePulsePlusTheCamerasConfiguredDelay) {
  EdgeAssociator::Config unwired{false, 0ns, 10ms, 2ms, 3ms};
  EdgeAssociator a(unwired);
  a.add_pulse_rt(0, 1s, 1s + 40us);
  TriggerEvent e;
  ASSERT_TRUE(a.try_take_rt(1s + 1ms, e));
  EXPECT_FALSE(e.has_strobe);
  EXPECT_EQ(e.exposure(), 1s + 40us + 3ms);
  // With the strobe wired its edge is the exposure, whatever the datasheet says.
  EdgeAssociator::Config wired_delay{true, 0ns, 10ms, 2ms, 3ms};
  EdgeAssociator b(wired_delay);
  b.add_pulse_rt(0, 1s, 1s + 40us);
  b.add_edge_rt(1s + 2500us);
  ASSERT_TRUE(b.try_take_rt(1s + 20ms, e));
  EXPECT_EQ(e.exposure(), 1s + 2500us);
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
  t.start(CycleGrid{1s, 20ms, 0.0}, 1);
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
  t2.start(CycleGrid{1s, 20ms, 0.0}, 1);
  clock2.t = 1s + 12 * 20ms + 10ms;
  TriggerEvent e;
  ASSERT_EQ(t2.try_take_rt(e), DriverStatus::kOk);
  EXPECT_EQ(e.strobe, got[0].strobe);
}

TEST(CycleGrid, SlotsAreTheNominalProductStretchedByTheDriftNeverASum) {
  const CycleGrid g{std::chrono::nanoseconds(5'000'000'123), 4ms, 150e-6};
  EXPECT_EQ(g.at(0), g.origin);
  // An hour of 4 ms cycles: 900000 slots, 150 ppm longer than nominal (540 ms).
  EXPECT_EQ(g.at(900'000) - g.origin, std::chrono::nanoseconds(3'600'000'000'000 + 540'000'000));
  for (const std::int64_t n : {0L, 1L, 17L, 900'000L, -3L}) {
    SCOPED_TRACE(n);
    EXPECT_EQ(g.first_slot_from(g.at(n), 0ns), n);
    EXPECT_EQ(g.first_slot_from(g.at(n) + 1ns, 0ns), n + 1);
    EXPECT_EQ(g.first_slot_from(g.at(n) + 1ms, 1ms), n);
  }
}

TEST(PulseSchedule, EveryNthSlotOnTheGridItFollowsAndOnAfterAStall) {
  PulseSchedule s;
  s.start(CycleGrid{1s, 4ms, 0.0}, 5, 1ms);
  EXPECT_EQ(s.next_slot(), 0);
  EXPECT_EQ(s.next_planned(), 1s + 1ms);
  EXPECT_EQ(s.interval(), 20ms);
  s.fired();
  EXPECT_EQ(s.next_slot(), 5);
  EXPECT_EQ(s.next_planned(), 1s + 21ms);
  // The master's grid, estimated anew: 2 ms later and 100 ppm slower; the slot stays 5.
  s.follow(CycleGrid{1s + 2ms, 4ms, 100e-6});
  EXPECT_EQ(s.next_slot(), 5);
  EXPECT_EQ(s.next_planned(), 1s + 2ms + 20ms + 2us + 1ms);
  // A stall to 1.1 s: slots up to 24 (at 1.098 s + 1 ms) have begun; the next one of the
  // schedule not begun is 25.
  s.skip_begun(1s + 100ms);
  EXPECT_EQ(s.next_slot(), 25);
  // No stall: nothing skipped.
  s.skip_begun(1s);
  EXPECT_EQ(s.next_slot(), 25);
}

TEST(SimTrigger, FollowsTheRobotsDriftingGridEveryFifthSlotKeepingItsPhase) {
  // The robot's 4 ms cycles are 150 ppm long: after 10 s the own grid would be 1.5 ms off.
  ManualClock clock;
  SimTriggerConfig c;
  c.offset = 500us;
  SimTrigger t(c, clock);
  const CycleGrid own{1s, 4ms, 0.0};
  const CycleGrid robot{1s, 4ms, 150e-6};
  t.start(own, 5);
  t.follow_rt(robot);
  std::vector<TriggerEvent> got;
  for (std::int64_t k = 0; k <= 2600; ++k) {
    clock.t = robot.at(k) + 2ms;
    TriggerEvent e;
    while (t.try_take_rt(e) == DriverStatus::kOk) {
      got.push_back(e);
    }
  }
  ASSERT_GE(got.size(), 500U);
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].tick, static_cast<std::int64_t>(5 * i));
    EXPECT_EQ(got[i].planned, robot.at(got[i].tick) + 500us);
  }
  // The peer: on the own grid the last pulse would be 1.5 ms early against the robot's slot.
  const TriggerEvent& last = got.back();
  EXPECT_GT(last.planned - (own.at(last.tick) + 500us), 1400us);
}

}  // namespace
// --- The pulse tie: a frame tied to the pulse that exposed it by the camera's own stamp ---

namespace tie {

TriggerEvent pulse(std::int64_t tick, std::chrono::nanoseconds fired,
                   std::chrono::nanoseconds strobe_delay = -1ns) {
  TriggerEvent e;
  e.tick = tick;
  e.planned = fired;
  e.fired = fired;
  e.has_strobe = strobe_delay >= 0ns;
  e.strobe = fired + strobe_delay;
  return e;
}

FrameInfo frame(std::uint64_t id, std::chrono::nanoseconds camera_stamp) {
  FrameInfo f;
  f.frame_id = id;
  f.device_mono = camera_stamp;
  f.trigger_stamp = 999s;  // whatever the driver put there: the tie replaces it
  return f;
}

}  // namespace tie

TEST(PulseTie, AFrameGetsTheStrobeOfTheOnePulseItsStampLiesNear) {
  PulseTie t(PulseTieConfig{2ms, 500us});
  const std::chrono::nanoseconds t0 = 10s;
  for (std::int64_t k = 0; k < 4; ++k) {
    t.add_pulse_rt(tie::pulse(k, t0 + k * 20ms, 3ms));  // strobe 3 ms after each pulse
  }
  // Camera stamps 0.5 ms (its delay) + up to 1.5 ms after the strobe: tied, in any order.
  FrameInfo f = tie::frame(7, t0 + 2 * 20ms + 3ms + 500us + 1500us);
  ASSERT_TRUE(t.tie_rt(f));
  EXPECT_EQ(f.trigger_stamp, t0 + 2 * 20ms + 3ms);
  EXPECT_EQ(t.last_tick(), 2);
  f = tie::frame(6, t0 + 20ms + 3ms + 500us - 1900us);
  ASSERT_TRUE(t.tie_rt(f));
  EXPECT_EQ(t.last_tick(), 1);
  EXPECT_EQ(t.stats().tied, 2U);
  EXPECT_EQ(t.stats().max_error_ns, 1'900'000);
  EXPECT_EQ(t.stats().sum_error_ns, 3'400'000);
  // 2.1 ms off the nearest strobe: not used, whatever it shows.
  f = tie::frame(8, t0 + 3 * 20ms + 3ms + 500us + 2100us);
  EXPECT_FALSE(t.tie_rt(f));
  EXPECT_EQ(f.trigger_stamp, 999s);  // untouched
  EXPECT_EQ(t.stats().no_pulse, 1U);
  // The same pulse a second time (a repeated capture the driver did not see): not used.
  f = tie::frame(9, t0 + 2 * 20ms + 3ms + 500us);
  EXPECT_FALSE(t.tie_rt(f));
  EXPECT_EQ(t.stats().pulse_taken, 1U);
  f = tie::frame(10, 0ns);  // no camera stamp at all
  EXPECT_FALSE(t.tie_rt(f));
  EXPECT_EQ(t.stats().unstamped, 1U);
  EXPECT_EQ(t.stats().rejected(), 3U);
}

TEST(PulseTie, WithoutAStrobeThePulseItselfIsTheExposureAndTwoInAWindowAreRefused) {
  // A window wider than half the pulses' spacing (the config forbids it; the tie still refuses
  // to guess).
  PulseTie t(PulseTieConfig{6ms, 0ns});
  t.add_pulse_rt(tie::pulse(0, 1s));
  t.add_pulse_rt(tie::pulse(1, 1s + 10ms));
  FrameInfo f = tie::frame(0, 1s + 5ms);
  EXPECT_FALSE(t.tie_rt(f));
  EXPECT_EQ(t.stats().ambiguous, 1U);
  f = tie::frame(0, 1s - 1ms);
  ASSERT_TRUE(t.tie_rt(f));
  EXPECT_EQ(f.trigger_stamp, 1s);
}

TEST(PulseTie, ACameraClockAWholePeriodOffTiesEveryFrameToTheWrongPulseUnseen) {
  // What the gate cannot see, and why the served frames carry a truth tag: each frame's stamp
  // one period early names the previous pulse, which is free, so every frame is "tied".
  PulseTie t(PulseTieConfig{2ms, 0ns});
  std::int64_t wrong = 0;
  for (std::int64_t k = 0; k < 10; ++k) {
    t.add_pulse_rt(tie::pulse(k, 1s + k * 20ms));
    FrameInfo f = tie::frame(static_cast<std::uint64_t>(k), 1s + (k - 1) * 20ms + 300us);
    if (t.tie_rt(f)) {
      wrong += t.last_tick() != k ? 1 : 0;
    }
  }
  EXPECT_EQ(t.stats().tied, 9U);  // frame 0 names a pulse never fired
  EXPECT_EQ(wrong, 9);
}

namespace {
class ScriptedCamera final : public Camera {
 public:
  std::vector<FrameInfo> frames;
  std::size_t next = 0;
  DriverStatus try_take_frame_rt(FrameInfo& info) noexcept override {
    if (next >= frames.size()) {
      return DriverStatus::kNoData;
    }
    info = frames[next++];
    return DriverStatus::kOk;
  }
  std::span<const std::uint8_t> row_rt(int /*row*/) noexcept override { return {}; }
};
}  // namespace

TEST(PulseTiedCamera, TakesTheTriggersPulsesFirstAndHandsOnOnlyTiedFrames) {
  ManualClock clock;
  SimTriggerConfig sc;
  sc.strobe_wired = true;
  sc.strobe_delay = 1ms;
  sc.strobe_jitter = 0ns;
  sc.strobe_window = 5ms;
  SimTrigger trigger(sc, clock);
  ScriptedCamera inner;
  PulseTiedCamera cam(inner, PulseTieConfig{500us, 0ns});
  cam.set_trigger(&trigger);
  const std::chrono::nanoseconds t0 = 2s;
  trigger.start(CycleGrid{t0, 20ms, 0.0}, 1);
  // Slot 0's pulse fires at t0 and its strobe 1 ms later; the frame comes in slot 1, stamped
  // at the strobe. A second frame 4 ms off every strobe is not used.
  inner.frames.push_back(tie::frame(0, t0 + 1ms + 100us));
  inner.frames.push_back(tie::frame(1, t0 + 20ms + 5ms));
  FrameInfo f;
  clock.t = t0 + 20ms;
  ASSERT_EQ(cam.try_take_frame_rt(f), DriverStatus::kOk);
  EXPECT_EQ(f.frame_id, 0U);
  EXPECT_EQ(f.trigger_stamp, t0 + 1ms);
  clock.t = t0 + 40ms;
  EXPECT_EQ(cam.try_take_frame_rt(f), DriverStatus::kNoData);
  EXPECT_EQ(cam.stats().tied, 1U);
  EXPECT_EQ(cam.stats().no_pulse, 1U);
  // The pulses it took are there for a report, oldest first.
  TriggerEvent e;
  ASSERT_EQ(cam.try_take_pulse_rt(e), DriverStatus::kOk);
  EXPECT_EQ(e.tick, 0);
  EXPECT_TRUE(e.has_strobe);
}

}  // namespace linetrack::drivers
