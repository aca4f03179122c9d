#pragma once
/// @file
/// The hardware trigger: a pulse per cycle that fires the camera, and optionally the camera's
/// strobe (exposure) output read back as rising edges. Both on CLOCK_MONOTONIC. The strobe edge
/// of a pulse, when wired, is the frame's exposure instant; without it the pulse is.
///
/// Sides: start()/stop() from a setup thread; try_take_rt() from the loop thread only.

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>

#include "linetrack/drivers/cycle_grid.hpp"
#include "linetrack/drivers/robot_interface.hpp"

namespace linetrack::drivers {

/// One fired pulse and what came back for it.
struct TriggerEvent {
  std::int64_t tick = -1;               ///< the loop slot it was fired for (0 = the first)
  std::chrono::nanoseconds planned{0};  ///< the slot's start on its grid + offset
  std::chrono::nanoseconds fired{0};    ///< when the output line went high
  bool has_strobe = false;              ///< a strobe edge was associated
  std::chrono::nanoseconds strobe{0};   ///< its stamp (kernel, CLOCK_MONOTONIC)
  /// The camera's trigger-to-exposure delay as configured (trigger.exposure_delay_s).
  std::chrono::nanoseconds exposure_delay{0};
  /// The exposure instant the loop uses: the strobe edge if any, else the pulse plus the
  /// configured delay.
  [[nodiscard]] std::chrono::nanoseconds exposure() const noexcept {
    return has_strobe ? strobe : fired + exposure_delay;
  }
};

struct TriggerStats {
  std::uint64_t pulses = 0;         ///< fired
  std::uint64_t late_pulses = 0;    ///< fired more than a period after their instant (skipped)
  std::uint64_t edges = 0;          ///< strobe edges seen
  std::uint64_t associated = 0;     ///< pulses with their strobe edge
  std::uint64_t missing_edges = 0;  ///< pulses whose window closed without an edge
  std::uint64_t extra_edges = 0;    ///< edges in no pulse's window, or a second one in a window
  std::uint64_t dropped = 0;        ///< records lost because the loop did not take them
};

class Trigger {
 public:
  virtual ~Trigger() = default;
  /// Fires a pulse at the start of slots 0, @p every, 2 @p every, ... of @p grid (+ the
  /// configured offset) until stop(). Not RT (may start threads).
  virtual void start(const CycleGrid& grid, std::int64_t every) = 0;
  /// The loop's grid as its clock master now estimates it (RSI: the robot's IPOC mapped into
  /// CLOCK_MONOTONIC): pulses not yet fired are planned on it. From the loop thread; RT-safe
  /// (wait-free hand-over to the pulse thread).
  virtual void follow_rt(const CycleGrid& grid) noexcept = 0;
  virtual void stop() = 0;
  /// The oldest pulse whose strobe window has closed, not yet taken; kNoData when none.
  /// RT-safe: no allocation, no locks, no blocking.
  virtual DriverStatus try_take_rt(TriggerEvent& event) noexcept = 0;
  /// Counters so far. Call from the loop thread (or after stop()).
  [[nodiscard]] virtual TriggerStats stats() const noexcept = 0;
};

/// Pairs pulses with strobe edges: the edge of a pulse is the first one in
/// [fired + window_begin, fired + window_end); the pulse is complete once the clock is past
/// fired + window_end + delivery (edges reach user space late). Edges before a window, and
/// further edges in it, are extra. Fixed capacity, no allocation; one thread.
class EdgeAssociator {
 public:
  struct Config {
    bool strobe_wired = false;
    std::chrono::nanoseconds window_begin{0};
    std::chrono::nanoseconds window_end{std::chrono::milliseconds(10)};
    std::chrono::nanoseconds delivery{std::chrono::milliseconds(5)};
    /// Without a strobe edge the exposure is the pulse plus this (the camera's datasheet).
    std::chrono::nanoseconds exposure_delay{0};
  };
  static constexpr std::size_t kCapacity = 64;

  explicit EdgeAssociator(const Config& config) noexcept : config_(config) {}
  void reset() noexcept;
  /// Pulses and edges in time order each. RT-safe.
  void add_pulse_rt(std::int64_t tick, std::chrono::nanoseconds planned,
                    std::chrono::nanoseconds fired) noexcept;
  void add_edge_rt(std::chrono::nanoseconds stamp) noexcept;
  /// The oldest pulse complete at @p now. RT-safe.
  bool try_take_rt(std::chrono::nanoseconds now, TriggerEvent& event) noexcept;
  [[nodiscard]] const TriggerStats& stats() const noexcept { return stats_; }
  /// Counts a pulse fired late (the source skipped its slot). RT-safe.
  void count_late_rt() noexcept { ++stats_.late_pulses; }

 private:
  Config config_;
  std::array<TriggerEvent, kCapacity> pulses_{};
  std::array<std::chrono::nanoseconds, kCapacity> edges_{};
  std::size_t pulse_head_ = 0;
  std::size_t pulse_count_ = 0;
  std::size_t edge_head_ = 0;
  std::size_t edge_count_ = 0;
  TriggerStats stats_;
};

}  // namespace linetrack::drivers
