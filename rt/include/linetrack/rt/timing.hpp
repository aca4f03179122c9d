#pragma once
/// @file
/// Allocation-free timing statistics: a fixed-bucket histogram of durations with percentiles.

#include <array>
#include <chrono>
#include <cstdint>

namespace linetrack::rt {

/// Durations in 1 us buckets up to kBuckets us; longer ones land in an overflow bucket but still
/// count for max(). record() is RT-safe (no allocation, O(1)).
class TimingHistogram {
 public:
  static constexpr std::size_t kBuckets = 20000;  // 20 ms at 1 us

  void record(std::chrono::nanoseconds d) noexcept {
    const std::int64_t us = d.count() < 0 ? 0 : d.count() / 1000;
    const auto i =
        static_cast<std::size_t>(us < static_cast<std::int64_t>(kBuckets) ? us : kBuckets);
    ++buckets_[i];
    ++count_;
    if (d > max_) {
      max_ = d;
    }
  }
  void reset() noexcept {
    buckets_.fill(0);
    count_ = 0;
    max_ = std::chrono::nanoseconds(0);
  }
  [[nodiscard]] std::uint64_t count() const noexcept { return count_; }
  [[nodiscard]] std::chrono::nanoseconds max() const noexcept { return max_; }
  /// Upper edge of the bucket holding the p-quantile (0 < p <= 1), in microseconds.
  [[nodiscard]] double percentile_us(double p) const noexcept {
    if (count_ == 0) {
      return 0.0;
    }
    const auto target = static_cast<std::uint64_t>(p * static_cast<double>(count_) + 0.999999);
    std::uint64_t seen = 0;
    for (std::size_t i = 0; i <= kBuckets; ++i) {
      seen += buckets_[i];
      if (seen >= target) {
        return i < kBuckets ? static_cast<double>(i + 1) : static_cast<double>(max_.count()) * 1e-3;
      }
    }
    return static_cast<double>(max_.count()) * 1e-3;
  }

 private:
  std::array<std::uint32_t, kBuckets + 1> buckets_{};
  std::uint64_t count_ = 0;
  std::chrono::nanoseconds max_{0};
};

}  // namespace linetrack::rt
