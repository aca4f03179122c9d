#include "linetrack/drivers/trigger/gpiod_trigger.hpp"

#include <gpiod.h>
#include <pthread.h>
#include <sched.h>
#include <time.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <thread>

#include "linetrack/drivers/clock.hpp"
#include "linetrack/drivers/trigger/pulse_schedule.hpp"
#include "linetrack/rt/spsc_ring.hpp"
#include "linetrack/rt/triple_buffer.hpp"

namespace linetrack::drivers {
namespace {

// Plain integers (ns on CLOCK_MONOTONIC): the ring needs nothrow default construction.
struct Pulse {
  std::int64_t tick = 0;
  std::int64_t planned_ns = 0;
  std::int64_t fired_ns = 0;
  bool late = false;
};

}  // namespace

struct GpiodTrigger::Impl {
  GpiodTriggerConfig config;
  gpiod_chip* chip = nullptr;
  gpiod_line* out = nullptr;
  gpiod_line* strobe = nullptr;
  std::atomic<bool> stop{false};
  std::thread pulser;
  std::thread edges;
  rt::SpscRing<Pulse, 64> pulse_ring;
  rt::SpscRing<std::int64_t, 64> edge_ring;
  std::atomic<std::uint64_t> ring_full{0};
  EdgeAssociator associator;
  MonotonicClock clock;
  PulseSchedule schedule;            // the pulse thread's
  rt::TripleBuffer<CycleGrid> grid;  // loop -> pulse thread

  explicit Impl(const GpiodTriggerConfig& c)
      : config(c),
        associator(EdgeAssociator::Config{c.strobe_line >= 0, std::chrono::nanoseconds(0),
                                          c.strobe_window, c.edge_delivery, c.exposure_delay}) {}

  void pulse_loop() {
    (void)pthread_setname_np(pthread_self(), "lt-trigger");
    if (config.priority > 0) {
      sched_param sp{};
      sp.sched_priority = config.priority;
      (void)pthread_setschedparam(pthread_self(), SCHED_FIFO,
                                  &sp);  // best effort: lateness shows in the report
    }
    while (!stop.load(std::memory_order_relaxed)) {
      if (grid.try_take_rt()) {
        schedule.follow(grid.front());  // the loop's newest grid (a clock master's estimate)
      }
      const std::int64_t k = schedule.next_slot();
      const std::chrono::nanoseconds planned = schedule.next_planned();
      sleep_until_monotonic(planned);
      if (stop.load(std::memory_order_relaxed)) {
        break;
      }
      // Stamped before the line goes high: a strobe edge can never precede its pulse's stamp.
      const std::chrono::nanoseconds fired = clock.now();
      (void)gpiod_line_set_value(out, 1);
      const bool late = fired - planned > schedule.interval();
      if (!pulse_ring.try_push_rt(Pulse{k, planned.count(), fired.count(), late})) {
        ring_full.fetch_add(1, std::memory_order_relaxed);
      }
      schedule.fired();
      sleep_until_monotonic(fired + config.pulse_width);
      (void)gpiod_line_set_value(out, 0);
      // After a stall: on to the next slot that has not begun (the grid stays).
      schedule.skip_begun(clock.now());
    }
  }

  void edge_loop() {
    (void)pthread_setname_np(pthread_self(), "lt-strobe");
    while (!stop.load(std::memory_order_relaxed)) {
      const timespec timeout{0, 100'000'000};  // to see stop within 0.1 s
      const int r = gpiod_line_event_wait(strobe, &timeout);
      if (r < 0) {
        // The chip went away (or the request broke): no busy loop; the missing edges count.
        sleep_until_monotonic(clock.now() + std::chrono::milliseconds(10));
        continue;
      }
      if (r == 0) {
        continue;
      }
      gpiod_line_event ev{};
      if (gpiod_line_event_read(strobe, &ev) == 0 &&
          ev.event_type == GPIOD_LINE_EVENT_RISING_EDGE) {
        // v1 uapi: since Linux 5.7 the kernel stamps line events with ktime_get_ns()
        // (CLOCK_MONOTONIC), before that on CLOCK_REALTIME. A stamp far from our clock's now is
        // the latter and is mapped by the clocks' offset.
        std::chrono::nanoseconds t =
            std::chrono::seconds(ev.ts.tv_sec) + std::chrono::nanoseconds(ev.ts.tv_nsec);
        const std::chrono::nanoseconds now = clock.now();
        if (t - now > std::chrono::seconds(10) || now - t > std::chrono::seconds(10)) {
          timespec real{};
          clock_gettime(CLOCK_REALTIME, &real);
          t -= std::chrono::seconds(real.tv_sec) + std::chrono::nanoseconds(real.tv_nsec) - now;
        }
        if (!edge_ring.try_push_rt(t.count())) {
          ring_full.fetch_add(1, std::memory_order_relaxed);
        }
      }
    }
  }
};

GpiodTrigger::GpiodTrigger(const GpiodTriggerConfig& config)
    : impl_(std::make_unique<Impl>(config)) {
  Impl& m = *impl_;
  const std::string where = "GPIO chip '" + config.chip + "'";
  m.chip = gpiod_chip_open_lookup(config.chip.c_str());
  if (m.chip == nullptr) {
    throw TriggerError(where + ": cannot open (" + std::strerror(errno) + ")");
  }
  const auto request = [&](unsigned offset, bool output) -> gpiod_line* {
    const std::string line = where + " line " + std::to_string(offset);
    if (offset >= gpiod_chip_num_lines(m.chip)) {
      throw TriggerError(line + ": the chip has " + std::to_string(gpiod_chip_num_lines(m.chip)) +
                         " lines");
    }
    gpiod_line* l = gpiod_chip_get_line(m.chip, offset);
    const int r = l == nullptr ? -1
                  : output     ? gpiod_line_request_output(l, "linetrack-trigger", 0)
                               : gpiod_line_request_rising_edge_events(l, "linetrack-strobe");
    if (r != 0) {
      throw TriggerError(line + ": cannot request it as " +
                         (output ? "output" : "rising-edge input") + " (" + std::strerror(errno) +
                         ")");
    }
    return l;
  };
  try {
    m.out = request(config.output_line, true);
    if (config.strobe_line >= 0) {
      if (static_cast<unsigned>(config.strobe_line) == config.output_line) {
        throw TriggerError(where + ": strobe line " + std::to_string(config.strobe_line) +
                           " is the trigger output line");
      }
      m.strobe = request(static_cast<unsigned>(config.strobe_line), false);
    }
  } catch (...) {
    gpiod_chip_close(m.chip);  // releases the lines requested so far
    throw;
  }
}

GpiodTrigger::~GpiodTrigger() {
  stop();
  gpiod_chip_close(impl_->chip);
}

void GpiodTrigger::start(const CycleGrid& grid, std::int64_t every) {
  stop();
  Impl& m = *impl_;
  m.stop = false;
  m.associator.reset();
  // Records of an earlier run must not pair with this one's (no thread runs here).
  Pulse p;
  while (m.pulse_ring.try_pop(p)) {
  }
  std::int64_t e = 0;
  while (m.edge_ring.try_pop(e)) {
  }
  m.schedule.start(grid, every, m.config.offset);
  (void)m.grid.try_take_rt();  // a grid an earlier run left is not this one's
  m.pulser = std::thread([&m] { m.pulse_loop(); });
  if (m.strobe != nullptr) {
    m.edges = std::thread([&m] { m.edge_loop(); });
  }
}

void GpiodTrigger::stop() {
  Impl& m = *impl_;
  m.stop = true;
  if (m.pulser.joinable()) {
    m.pulser.join();
  }
  if (m.edges.joinable()) {
    m.edges.join();
  }
  (void)gpiod_line_set_value(m.out, 0);
}

void GpiodTrigger::follow_rt(const CycleGrid& grid) noexcept {
  impl_->grid.back() = grid;
  (void)impl_->grid.publish();
}

DriverStatus GpiodTrigger::try_take_rt(TriggerEvent& event) noexcept {
  Impl& m = *impl_;
  Pulse p;
  while (m.pulse_ring.try_pop(p)) {
    if (p.late) {
      m.associator.count_late_rt();
    }
    m.associator.add_pulse_rt(p.tick, std::chrono::nanoseconds(p.planned_ns),
                              std::chrono::nanoseconds(p.fired_ns));
  }
  std::int64_t e = 0;
  while (m.edge_ring.try_pop(e)) {
    m.associator.add_edge_rt(std::chrono::nanoseconds(e));
  }
  return m.associator.try_take_rt(m.clock.now(), event) ? DriverStatus::kOk : DriverStatus::kNoData;
}

TriggerStats GpiodTrigger::stats() const noexcept {
  TriggerStats s = impl_->associator.stats();
  s.dropped += impl_->ring_full.load(std::memory_order_relaxed);
  return s;
}

}  // namespace linetrack::drivers
