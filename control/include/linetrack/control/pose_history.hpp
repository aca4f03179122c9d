#pragma once
/// @file
/// Fixed-capacity history of stamped joint samples, so that the camera module can find the
/// joints at an exposure instant that lies between (or several steps before) joint samples.

#include <chrono>
#include <cstddef>
#include <vector>

#include "linetrack/control/types.hpp"

namespace linetrack::control {

class PoseHistory {
 public:
  static constexpr std::size_t kDefaultCapacity = 64;
  /// Storage for @p capacity samples is allocated here, never later.
  explicit PoseHistory(std::size_t capacity = kDefaultCapacity) : entries_(capacity) {}

  /// Appends a sample; stamps must increase. RT-safe.
  void push_rt(std::chrono::nanoseconds stamp, const JointVector& q) noexcept;
  /// The joints at @p stamp, interpolated by a cubic through the neighbouring samples (quadratic
  /// in the newest interval); false if outside the stored span. RT-safe.
  bool interpolate_rt(std::chrono::nanoseconds stamp, JointVector& q) const noexcept;
  void clear_rt() noexcept { size_ = 0; }
  [[nodiscard]] std::size_t size() const noexcept { return size_; }

 private:
  struct Entry {
    std::chrono::nanoseconds stamp{0};
    JointVector q = JointVector::Zero();
  };
  [[nodiscard]] const Entry& from_oldest(std::size_t i) const noexcept {
    return entries_[(head_ + entries_.size() - size_ + i) % entries_.size()];
  }
  std::vector<Entry> entries_;
  std::size_t head_ = 0;  // next write position
  std::size_t size_ = 0;
};

}  // namespace linetrack::control
