#include "linetrack/control/pose_history.hpp"

#include <algorithm>

namespace linetrack::control {

void PoseHistory::push_rt(std::chrono::nanoseconds stamp, const JointVector& q) noexcept {
  if (size_ > 0 && stamp <= from_oldest(size_ - 1).stamp) {
    return;  // stamps must increase; a repeated or older sample is dropped
  }
  entries_[head_] = Entry{stamp, q};
  head_ = (head_ + 1) % entries_.size();
  if (size_ < entries_.size()) {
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
      // Lagrange polynomial through the bracketing samples and one more on each side where they
      // exist: linear interpolation would shrink an oscillating motion by (w T)^2 / 8, which
      // the test motion would read as a scale error.
      const std::size_t first = i >= 2 ? i - 2 : i - 1;
      const std::size_t last = std::min(size_ - 1, i + 1);
      // Differences in integer nanoseconds first: absolute stamps lose precision as doubles.
      const std::chrono::nanoseconds t0 = from_oldest(i).stamp;
      const double t = static_cast<double>((stamp - t0).count());
      q.setZero();
      for (std::size_t m = first; m <= last; ++m) {
        double w = 1.0;
        const double tm = static_cast<double>((from_oldest(m).stamp - t0).count());
        for (std::size_t n = first; n <= last; ++n) {
          if (n != m) {
            const double tn = static_cast<double>((from_oldest(n).stamp - t0).count());
            w *= (t - tn) / (tm - tn);
          }
        }
        q += w * from_oldest(m).q;
      }
      return true;
    }
  }
  return false;
}

}  // namespace linetrack::control
