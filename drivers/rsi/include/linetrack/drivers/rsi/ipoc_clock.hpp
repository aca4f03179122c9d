#pragma once
/// @file
/// The robot's clock (IPOC, ms) mapped into CLOCK_MONOTONIC, estimated online from the receive
/// stamps of its packets.
///
/// A packet leaves the controller at its IPOC and reaches us after a transport delay that is
/// never negative and only sometimes large (a busy NIC, a late scheduler). The lower envelope of
/// (receive stamp - IPOC) is therefore the controller's clock plus the smallest delay; delayed
/// packets lie above it and do not move it. The estimator keeps the minimum per window of
/// kWindow packets; the line through the last two window minima gives the offset and the drift.
/// Jitter is the spread of the receive stamps above the envelope. Fixed storage, RT-safe.

#include <chrono>
#include <cstdint>

namespace linetrack::drivers::rsi {

/// The estimate at one instant, as a plain value other threads can be handed: CLOCK_MONOTONIC
/// of an IPOC is (ipoc - ipoc0) ms + envelope + drift x ((ipoc - ipoc0) ms - envelope_at).
struct IpocMapping {
  std::int64_t ipoc0_ms = 0;
  std::int64_t envelope_ns = 0;
  std::int64_t envelope_at_ns = 0;
  double drift = 0.0;        ///< ns per ns of IPOC
  std::int64_t samples = 0;  ///< packets the estimate has seen (0: no estimate)
  bool drift_known = false;
  /// CLOCK_MONOTONIC of @p ipoc_ms (0 without an estimate). RT-safe.
  [[nodiscard]] std::chrono::nanoseconds to_monotonic(std::int64_t ipoc_ms) const noexcept;
};

class IpocClock {
 public:
  static constexpr std::int64_t kWindow = 250;  ///< packets per envelope window (1 s at 4 ms)

  /// A packet with @p ipoc_ms arrived at @p received (CLOCK_MONOTONIC). RT-safe.
  void add_rt(std::int64_t ipoc_ms, std::chrono::nanoseconds received) noexcept;
  /// CLOCK_MONOTONIC of @p ipoc_ms on the current estimate (before the first packet: 0). RT-safe.
  [[nodiscard]] std::chrono::nanoseconds to_monotonic(std::int64_t ipoc_ms) const noexcept {
    return mapping().to_monotonic(ipoc_ms);
  }
  /// The current estimate as a value. RT-safe.
  [[nodiscard]] IpocMapping mapping() const noexcept {
    return IpocMapping{ipoc0_, envelope_, envelope_at_, drift_, samples_, windows_ >= 2};
  }
  /// Drift of the robot's clock against CLOCK_MONOTONIC (ppm, positive: the robot's ms are
  /// longer); 0 until two windows are complete.
  [[nodiscard]] double drift_ppm() const noexcept { return drift_ * 1e6; }
  /// Whether the drift is estimated (two complete windows).
  [[nodiscard]] bool drift_known() const noexcept { return windows_ >= 2; }
  /// Largest receive stamp above the envelope seen (ns): the transport's jitter.
  [[nodiscard]] std::chrono::nanoseconds jitter_max() const noexcept { return jitter_max_; }
  /// Mean receive stamp above the envelope (ns).
  [[nodiscard]] double jitter_mean_ns() const noexcept {
    return samples_ > 0 ? jitter_sum_ / static_cast<double>(samples_) : 0.0;
  }
  [[nodiscard]] std::int64_t samples() const noexcept { return samples_; }

 private:
  // (received - ipoc x 1 ms) in ns, relative to the first packet's ipoc to keep doubles exact.
  std::int64_t ipoc0_ = 0;
  std::int64_t samples_ = 0;
  std::int64_t windows_ = 0;
  std::int64_t in_window_ = 0;
  std::int64_t window_min_ = 0;     // of the current window
  std::int64_t window_min_at_ = 0;  // its ipoc (relative)
  std::int64_t last_min_ = 0;       // the last complete window's minimum ...
  std::int64_t last_min_at_ = 0;    // ... and its ipoc
  std::int64_t envelope_ = 0;       // offset at envelope_at_ (ns)
  std::int64_t envelope_at_ = 0;
  double drift_ = 0.0;  // ns per ns of IPOC
  std::chrono::nanoseconds jitter_max_{0};
  double jitter_sum_ = 0.0;
};

}  // namespace linetrack::drivers::rsi
