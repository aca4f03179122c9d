#pragma once
/// @file
/// The loop's slots on CLOCK_MONOTONIC: slot n begins at origin + n x period, stretched by the
/// clock rate of whoever keeps the grid. On the loop's own clock the rate is exactly 1; with a
/// robot controller as the clock master (KUKA RSI) its cycles are its clock's (IPOC) mapped into
/// CLOCK_MONOTONIC, which drifts (tens to hundreds of ppm). A camera trigger planned on this grid
/// keeps a fixed phase to the robot's joint samples however long the run.
///
/// Plain value, copyable between threads (e.g. through rt::TripleBuffer).

#include <chrono>
#include <cmath>
#include <cstdint>

namespace linetrack::drivers {

struct CycleGrid {
  std::chrono::nanoseconds origin{0};  ///< start of slot 0 on CLOCK_MONOTONIC
  std::chrono::nanoseconds period{0};  ///< the nominal slot length (the master's cycle)
  /// CLOCK_MONOTONIC ns per nominal ns, minus 1 (positive: the master's cycles are longer).
  double drift = 0.0;

  /// Start of slot @p n: the nominal offset n x period (an integer product, never a sum),
  /// plus the drift's share of it. RT-safe.
  [[nodiscard]] std::chrono::nanoseconds at(std::int64_t n) const noexcept {
    const std::chrono::nanoseconds nominal = n * period;
    return origin + nominal +
           std::chrono::nanoseconds(std::llround(drift * static_cast<double>(nominal.count())));
  }
  /// The first slot n with at(n) + @p offset >= @p t (period > 0). RT-safe.
  [[nodiscard]] std::int64_t first_slot_from(std::chrono::nanoseconds t,
                                             std::chrono::nanoseconds offset) const noexcept {
    const double slot = static_cast<double>((t - origin - offset).count()) /
                        (static_cast<double>(period.count()) * (1.0 + drift));
    auto n = static_cast<std::int64_t>(std::floor(slot));
    // The estimate in doubles only finds the neighbourhood; the grid's own instants decide.
    while (at(n) + offset < t) {
      ++n;
    }
    while (at(n - 1) + offset >= t) {
      --n;
    }
    return n;
  }
};

}  // namespace linetrack::drivers
