#include "linetrack/control/pose_history.hpp"

namespace linetrack::control {

void PoseHistory::push_rt(std::chrono::nanoseconds stamp, const JointVector& q) noexcept {
  entries_[head_] = Entry{stamp, q};
  head_ = (head_ + 1) % kCapacity;
  if (size_ < kCapacity) {
    ++size_;
  }
}

bool PoseHistory::interpolate_rt(std::chrono::nanoseconds stamp, JointVector& q) const noexcept {
  if (size_ == 0) {
    return false;
  }
  const Entry& newest = from_oldest(size_ - 1);
  if (stamp == newest.stamp) {
    q = newest.q;
    return true;
  }
  if (stamp > newest.stamp || stamp < from_oldest(0).stamp) {
    return false;
  }
  // Newest first: the exposure is usually within the last few samples.
  for (std::size_t i = size_ - 1; i > 0; --i) {
    const Entry& b = from_oldest(i);
    const Entry& a = from_oldest(i - 1);
    if (stamp >= a.stamp && stamp <= b.stamp) {
      const double w = static_cast<double>((stamp - a.stamp).count()) /
                       static_cast<double>((b.stamp - a.stamp).count());
      q = a.q + w * (b.q - a.q);
      return true;
    }
  }
  return false;
}

}  // namespace linetrack::control
