#include "linetrack/drivers/rsi/ipoc_clock.hpp"

#include <algorithm>

namespace linetrack::drivers::rsi {

void IpocClock::add_rt(std::int64_t ipoc_ms, std::chrono::nanoseconds received) noexcept {
  if (samples_ == 0) {
    ipoc0_ = ipoc_ms;
  }
  const std::int64_t at = (ipoc_ms - ipoc0_) * 1'000'000;  // ns of robot time since the first
  const std::int64_t offset = received.count() - at;
  if (samples_ == 0) {
    envelope_ = offset;
    envelope_at_ = at;
    window_min_ = offset;
    window_min_at_ = at;
  }
  ++samples_;
  // Above the envelope: the delay of this packet beyond the smallest one (jitter).
  const std::int64_t predicted =
      envelope_ + static_cast<std::int64_t>(drift_ * static_cast<double>(at - envelope_at_));
  const std::int64_t above = offset - predicted;
  if (above < 0) {
    // Earlier than the envelope: the envelope itself moves down to it (a smaller delay than
    // seen so far, or the drift's estimate lagging).
    envelope_ = offset;
    envelope_at_ = at;
  } else {
    jitter_max_ = std::max(jitter_max_, std::chrono::nanoseconds(above));
    jitter_sum_ += static_cast<double>(above);
  }
  if (in_window_ == 0 || offset < window_min_) {
    window_min_ = offset;
    window_min_at_ = at;
  }
  if (++in_window_ == kWindow) {
    if (windows_ >= 1 && window_min_at_ != last_min_at_) {
      drift_ = static_cast<double>(window_min_ - last_min_) /
               static_cast<double>(window_min_at_ - last_min_at_);
      // The envelope follows the newest window's minimum on the new slope.
      envelope_ = window_min_;
      envelope_at_ = window_min_at_;
    }
    last_min_ = window_min_;
    last_min_at_ = window_min_at_;
    ++windows_;
    in_window_ = 0;
  }
}

std::chrono::nanoseconds IpocMapping::to_monotonic(std::int64_t ipoc_ms) const noexcept {
  if (samples == 0) {
    return std::chrono::nanoseconds(0);
  }
  const std::int64_t at = (ipoc_ms - ipoc0_ms) * 1'000'000;
  return std::chrono::nanoseconds(
      at + envelope_ns +
      static_cast<std::int64_t>(drift * static_cast<double>(at - envelope_at_ns)));
}

}  // namespace linetrack::drivers::rsi
