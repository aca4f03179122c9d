#pragma once
/// @file
/// `linetrack trigger-test`: fires N triggers through the configured trigger (GPIO or
/// simulated) at the loop period and reports, per pulse, its planned instant, when it fired and
/// the strobe edge associated with it; and over all pulses the pulse lateness, the
/// trigger-to-strobe latency (p50/p99/max, jitter), the estimated constant offset with its
/// spread, and the lost and extra edges. The numbers are measured, never asserted against
/// timing limits (that is the rig's operator's call). Cameras join in a later step.

#include <cstddef>
#include <iosfwd>
#include <vector>

#include "linetrack/drivers/trigger/trigger.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {

struct LatencyStats {
  std::size_t count = 0;
  double p50_us = 0.0;
  double p99_us = 0.0;
  double max_us = 0.0;
  double mean_us = 0.0;
  double stddev_us = 0.0;  ///< the jitter
};

struct TriggerTestReport {
  std::string driver;
  std::size_t requested = 0;
  std::vector<drivers::TriggerEvent> events;
  drivers::TriggerStats stats;
  LatencyStats pulse_lateness;     ///< fired - planned
  LatencyStats trigger_to_strobe;  ///< strobe - fired, over the associated pulses
  bool strobe_wired = false;
};

/// Runs the test; throws TriggerError or ConfigError at set-up.
TriggerTestReport run_trigger_test(const AppConfig& config, std::size_t count);

void print_trigger_test_text(std::ostream& os, const TriggerTestReport& r);
void print_trigger_test_json(std::ostream& os, const TriggerTestReport& r);

}  // namespace linetrack::firmware
