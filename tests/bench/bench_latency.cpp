// Wake-up latency of the executive's loop (SCHED_FIFO, mlockall, absolute clock_nanosleep) with
// an empty body, to be compared with cyclictest at the same period and priority under the same
// load (scripts/bench.sh runs both). Prints p50, p99, max in microseconds.
#include <algorithm>
#include <cstdio>
#include <memory>
#include <string>

#include "linetrack/rt/executive.hpp"
#include "linetrack/rt/loop_clock.hpp"
#include "linetrack/rt/timing.hpp"

using namespace linetrack;

namespace {
class Empty final : public rt::CycleBody {
 public:
  explicit Empty(std::int64_t n) : n_(n) {}
  rt::CycleAction cycle_rt(std::int64_t tick, rt::StopRequest /*stop*/) noexcept override {
    return tick + 1 >= n_ ? rt::CycleAction::kStop : rt::CycleAction::kContinue;
  }

 private:
  std::int64_t n_;
};
}  // namespace

int main(int argc, char** argv) {
  const long period_us = argc > 1 ? std::stol(argv[1]) : 1000;
  const long cycles = argc > 2 ? std::stol(argv[2]) : 10000;
  const int prio = argc > 3 ? std::stoi(argv[3]) : 80;
  rt::ExecutiveConfig cfg;
  cfg.period = std::chrono::microseconds(period_us);
  cfg.priority = prio;
  const rt::RtSetup setup = rt::prepare_loop_thread(cfg);
  rt::MonotonicClock clock;
  auto ring = std::make_unique<rt::TimingRing>();
  rt::TimingHistogram h;
  // The ring is drained by this thread after the run: size it by running in chunks.
  std::int64_t done = 0;
  while (done < cycles) {
    const std::int64_t chunk = std::min<std::int64_t>(cycles - done, 4000);
    Empty b(chunk);
    rt::Executive e(cfg, clock);
    (void)e.run(b, ring.get(), nullptr);
    rt::TimingSample s;
    while (ring->try_pop(s)) {
      h.record(s.wakeup_latency);
    }
    done += chunk;
  }
  std::printf("%.1f %.1f %.1f %s\n", h.percentile_us(0.5), h.percentile_us(0.99),
              static_cast<double>(h.max().count()) * 1e-3,
              setup.realtime() ? "rt" : ("not-rt:" + setup.problems).c_str());
  return 0;
}
