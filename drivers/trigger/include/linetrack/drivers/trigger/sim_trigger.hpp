#pragma once
/// @file
/// The simulated trigger behind the Trigger interface: pulses exactly at their instants on a
/// given clock, strobe edges a configured delay (plus seeded jitter) later, and injected faults
/// (a missing edge every n-th pulse, an extra edge every m-th). The pairing is the hardware
/// trigger's (EdgeAssociator), so tests of the association run without GPIO.

#include <chrono>
#include <cstdint>
#include <random>

#include "linetrack/drivers/clock.hpp"
#include "linetrack/drivers/trigger/pulse_schedule.hpp"
#include "linetrack/drivers/trigger/trigger.hpp"

namespace linetrack::drivers {

struct SimTriggerConfig {
  std::chrono::nanoseconds offset{0};
  bool strobe_wired = true;
  std::chrono::nanoseconds strobe_delay{std::chrono::microseconds(1500)};
  std::chrono::nanoseconds strobe_jitter{std::chrono::microseconds(100)};  ///< uniform +-
  std::chrono::nanoseconds strobe_window{std::chrono::milliseconds(10)};
  /// Without a strobe edge the exposure is the pulse plus this (trigger.exposure_delay_s).
  std::chrono::nanoseconds exposure_delay{0};
  std::uint64_t missing_every = 0;  ///< pulse k with k % n == n - 1 gets no edge; 0: none
  std::uint64_t extra_every = 0;    ///< after pulse k with k % m == m - 1 a stray edge; 0: none
  std::uint64_t seed = 1;
};

class SimTrigger final : public Trigger {
 public:
  SimTrigger(const SimTriggerConfig& config, const Clock& clock);
  void start(const CycleGrid& grid, std::int64_t every) override;
  void follow_rt(const CycleGrid& grid) noexcept override { schedule_.follow(grid); }
  void stop() override { running_ = false; }
  DriverStatus try_take_rt(TriggerEvent& event) noexcept override;
  [[nodiscard]] TriggerStats stats() const noexcept override { return associator_.stats(); }

 private:
  SimTriggerConfig config_;
  const Clock& clock_;
  EdgeAssociator associator_;
  std::mt19937_64 rng_;
  PulseSchedule schedule_;
  bool running_ = false;
};

}  // namespace linetrack::drivers
