#pragma once
/// @file
/// Fixed-capacity history of stamped joint samples, so that the camera module can find the
/// joints at an exposure instant that lies between (or several steps before) joint samples.

#include <array>
#include <chrono>
#include <cstddef>

#include "linetrack/control/types.hpp"

namespace linetrack::control {

class PoseHistory {
 public:
  static constexpr std::size_t kCapacity = 64;

  /// Appends a sample; stamps must increase. RT-safe.
  void push_rt(std::chrono::nanoseconds stamp, const JointVector& q) noexcept;
  /// Linear interpolation of the joints at @p stamp; false if outside the stored span. RT-safe.
  bool interpolate_rt(std::chrono::nanoseconds stamp, JointVector& q) const noexcept;
  void clear_rt() noexcept { size_ = 0; }
  [[nodiscard]] std::size_t size() const noexcept { return size_; }

 private:
  struct Entry {
    std::chrono::nanoseconds stamp{0};
    JointVector q = JointVector::Zero();
  };
  [[nodiscard]] const Entry& from_oldest(std::size_t i) const noexcept {
    return entries_[(head_ + kCapacity - size_ + i) % kCapacity];
  }
  std::array<Entry, kCapacity> entries_{};
  std::size_t head_ = 0;  // next write position
  std::size_t size_ = 0;
};

}  // namespace linetrack::control
