#include "linetrack/firmware/trigger_test.hpp"

#include <algorithm>
#include <cmath>
#include <memory>
#include <nlohmann/json.hpp>
#include <ostream>

#include "linetrack/drivers/clock.hpp"
#include "linetrack/drivers/trigger/gpiod_trigger.hpp"
#include "linetrack/drivers/trigger/sim_trigger.hpp"

namespace linetrack::firmware {
namespace {

LatencyStats stats_of(std::vector<double> us) {
  LatencyStats s;
  s.count = us.size();
  if (us.empty()) {
    return s;
  }
  std::sort(us.begin(), us.end());
  const auto at = [&](double q) {
    return us[std::min(us.size() - 1,
                       static_cast<std::size_t>(q * static_cast<double>(us.size())))];
  };
  s.p50_us = at(0.5);
  s.p99_us = at(0.99);
  s.max_us = us.back();
  double sum = 0.0;
  for (const double v : us) {
    sum += v;
  }
  s.mean_us = sum / static_cast<double>(us.size());
  double sq = 0.0;
  for (const double v : us) {
    sq += (v - s.mean_us) * (v - s.mean_us);
  }
  s.stddev_us = us.size() > 1 ? std::sqrt(sq / static_cast<double>(us.size() - 1)) : 0.0;
  return s;
}

double us_of(std::chrono::nanoseconds d) { return static_cast<double>(d.count()) * 1e-3; }

nlohmann::json json_of(const LatencyStats& s) {
  return {{"count", s.count},   {"p50_us", s.p50_us},   {"p99_us", s.p99_us},
          {"max_us", s.max_us}, {"mean_us", s.mean_us}, {"stddev_us", s.stddev_us}};
}

}  // namespace

TriggerTestReport run_trigger_test(const AppConfig& config, std::size_t count) {
  const drivers::MonotonicClock clock;
  std::unique_ptr<drivers::Trigger> trigger;
  TriggerTestReport r;
  r.requested = count;
  if (config.trigger.kind == TriggerKind::kGpiod) {
    trigger = std::make_unique<drivers::GpiodTrigger>(config.trigger.gpiod);
    r.driver = "gpiod " + config.trigger.gpiod.chip + " line " +
               std::to_string(config.trigger.gpiod.output_line);
    r.strobe_wired = config.trigger.gpiod.strobe_line >= 0;
  } else {
    trigger = std::make_unique<drivers::SimTrigger>(config.trigger.sim, clock);
    r.driver = "sim";
    r.strobe_wired = config.trigger.sim.strobe_wired;
  }
  const std::chrono::nanoseconds period = config.cycle.period;
  const std::chrono::nanoseconds epoch = clock.now() + period;
  trigger->start(epoch, period);
  r.events.reserve(count);
  // Poll once per period, half a period after each slot (as the loop's cycle would), until all
  // N pulses are complete or well past their time.
  const auto give_up = epoch + static_cast<std::int64_t>(count + 10) * period;
  for (std::int64_t k = 0; r.events.size() < count && clock.now() < give_up; ++k) {
    const std::chrono::nanoseconds wake = epoch + k * period + period / 2;
    drivers::sleep_until_monotonic(wake);
    drivers::TriggerEvent e;
    while (r.events.size() < count && trigger->try_take_rt(e) == drivers::DriverStatus::kOk) {
      r.events.push_back(e);
    }
  }
  trigger->stop();
  r.stats = trigger->stats();
  std::vector<double> late;
  std::vector<double> strobe;
  for (const auto& e : r.events) {
    late.push_back(us_of(e.fired - e.planned));
    if (e.has_strobe) {
      strobe.push_back(us_of(e.strobe - e.fired));
    }
  }
  r.pulse_lateness = stats_of(late);
  r.trigger_to_strobe = stats_of(strobe);
  return r;
}

void print_trigger_test_text(std::ostream& os, const TriggerTestReport& r) {
  const auto line = [&](const char* name, const LatencyStats& s) {
    os << "  " << name << ": p50 " << s.p50_us << " us, p99 " << s.p99_us << " us, max " << s.max_us
       << " us, jitter (std) " << s.stddev_us << " us over " << s.count << "\n";
  };
  os << "trigger-test: " << r.events.size() << " of " << r.requested << " pulses on " << r.driver
     << "\n";
  line("pulse lateness (fired - planned)", r.pulse_lateness);
  if (r.strobe_wired) {
    line("trigger -> strobe", r.trigger_to_strobe);
    os << "  estimated constant trigger -> exposure offset: " << r.trigger_to_strobe.mean_us
       << " us +- " << r.trigger_to_strobe.stddev_us << " us\n";
  } else {
    os << "  strobe not wired: the pulse is the exposure instant\n";
  }
  const auto& s = r.stats;
  os << "  edges " << s.edges << ", associated " << s.associated << ", missing " << s.missing_edges
     << ", extra " << s.extra_edges << ", late pulses " << s.late_pulses << ", dropped "
     << s.dropped << "\n";
  for (const auto& e : r.events) {
    if (r.strobe_wired && !e.has_strobe) {
      os << "  missing strobe edge for pulse " << e.tick << "\n";
    }
  }
}

void print_trigger_test_json(std::ostream& os, const TriggerTestReport& r) {
  nlohmann::json events = nlohmann::json::array();
  for (const auto& e : r.events) {
    events.push_back({{"tick", e.tick},
                      {"planned_ns", e.planned.count()},
                      {"fired_ns", e.fired.count()},
                      {"strobe_ns", e.has_strobe ? nlohmann::json(e.strobe.count()) : nullptr}});
  }
  const auto& s = r.stats;
  nlohmann::json j = {{"driver", r.driver},
                      {"requested", r.requested},
                      {"pulses", r.events.size()},
                      {"strobe_wired", r.strobe_wired},
                      {"pulse_lateness", json_of(r.pulse_lateness)},
                      {"trigger_to_strobe", json_of(r.trigger_to_strobe)},
                      {"offset_estimate_us", r.trigger_to_strobe.mean_us},
                      {"offset_spread_us", r.trigger_to_strobe.stddev_us},
                      {"edges", s.edges},
                      {"associated", s.associated},
                      {"missing_edges", s.missing_edges},
                      {"extra_edges", s.extra_edges},
                      {"late_pulses", s.late_pulses},
                      {"dropped", s.dropped},
                      {"events", events}};
  os << j.dump() << "\n";
}

}  // namespace linetrack::firmware
