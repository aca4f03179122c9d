#include "linetrack/drivers/trigger/sim_trigger.hpp"

namespace linetrack::drivers {

SimTrigger::SimTrigger(const SimTriggerConfig& config, const Clock& clock)
    : config_(config),
      clock_(clock),
      associator_(EdgeAssociator::Config{config.strobe_wired, std::chrono::nanoseconds(0),
                                         config.strobe_window, std::chrono::nanoseconds(0),
                                         config.exposure_delay}),
      rng_(config.seed) {}

void SimTrigger::start(const CycleGrid& grid, std::int64_t every) {
  schedule_.start(grid, every, config_.offset);
  associator_.reset();
  rng_.seed(config_.seed);
  running_ = true;
}

DriverStatus SimTrigger::try_take_rt(TriggerEvent& event) noexcept {
  const std::chrono::nanoseconds now = clock_.now();
  while (running_ && schedule_.next_planned() <= now) {
    const std::int64_t k = schedule_.next_slot();
    const std::chrono::nanoseconds planned = schedule_.next_planned();
    schedule_.fired();
    associator_.add_pulse_rt(k, planned, planned);
    const auto n = static_cast<std::uint64_t>(k / schedule_.every());  // the pulse's number
    const bool missing =
        config_.missing_every > 0 && n % config_.missing_every == config_.missing_every - 1;
    if (config_.strobe_wired && !missing) {
      const auto j = config_.strobe_jitter.count();
      const std::int64_t jitter =
          j > 0 ? std::uniform_int_distribution<std::int64_t>(-j, j)(rng_) : 0;
      associator_.add_edge_rt(planned + config_.strobe_delay + std::chrono::nanoseconds(jitter));
    }
    if (config_.extra_every > 0 && n % config_.extra_every == config_.extra_every - 1) {
      // A stray edge half a period after the pulse, outside its window.
      associator_.add_edge_rt(planned + schedule_.interval() / 2);
    }
  }
  return associator_.try_take_rt(now, event) ? DriverStatus::kOk : DriverStatus::kNoData;
}

}  // namespace linetrack::drivers
