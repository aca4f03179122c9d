#include "linetrack/control/feedforward.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace linetrack::control {

JointVector apply_feedforward_rt(const FeedforwardModel& model,
                                 const DesiredWindow& desired) noexcept {
  const JointVector& q0 = desired.at(0);
  JointVector u = q0;
  for (std::size_t i = 1; i <= model.future_taps; ++i) {
    const JointVector dq = desired.at(static_cast<std::ptrdiff_t>(i)) - q0;
    for (std::size_t j = 0; j < kJoints; ++j) {
      u[static_cast<Eigen::Index>(j)] += model.future[j][i - 1] * dq[static_cast<Eigen::Index>(j)];
    }
  }
  for (std::size_t m = 1; m <= model.past_taps; ++m) {
    const JointVector dq = desired.at(-static_cast<std::ptrdiff_t>(m)) - q0;
    for (std::size_t j = 0; j < kJoints; ++j) {
      u[static_cast<Eigen::Index>(j)] += model.past[j][m - 1] * dq[static_cast<Eigen::Index>(j)];
    }
  }
  return u;
}

FeedforwardModel identify_feedforward(std::span<const JointVector> commanded,
                                      std::span<const JointVector> measured,
                                      std::chrono::nanoseconds period, std::size_t future_taps,
                                      std::size_t past_taps, double ridge,
                                      std::span<const std::uint8_t> usable) {
  if (future_taps > kMaxFutureTaps || past_taps > kMaxPastTaps) {
    throw std::invalid_argument("too many feedforward taps");
  }
  if (commanded.size() != measured.size()) {
    throw std::invalid_argument("commanded and measured runs differ in length");
  }
  const std::size_t taps = future_taps + past_taps;
  if (measured.size() < past_taps + future_taps + 10 * (taps + 1)) {
    throw std::invalid_argument("excitation run too short for the requested taps");
  }
  FeedforwardModel model;
  model.period = period;
  model.future_taps = future_taps;
  model.past_taps = past_taps;
  if (!usable.empty() && usable.size() != measured.size()) {
    throw std::invalid_argument("the usable mask differs in length from the run");
  }
  const std::size_t first = past_taps;
  const std::size_t last = measured.size() - future_taps;  // exclusive
  // The rows whose window [k - past, k + future] holds only usable samples.
  std::vector<std::size_t> keep;
  keep.reserve(last - first);
  std::size_t bad_until = 0;  // the first k whose window no longer holds the last bad sample
  for (std::size_t i = 0; i < measured.size(); ++i) {
    if (!usable.empty() && usable[i] == 0) {
      bad_until = i + past_taps + 1;
    }
    // Row k = i - future_taps: its window ends at i.
    if (i >= future_taps + first && i - future_taps < last && i >= bad_until + future_taps) {
      keep.push_back(i - future_taps);
    }
  }
  if (keep.size() < 10 * (taps + 1)) {
    throw std::invalid_argument("too few usable samples in the excitation run for the taps");
  }
  const auto rows = static_cast<Eigen::Index>(keep.size());
  model.samples = keep.size();
  for (std::size_t j = 0; j < kJoints; ++j) {
    const auto jj = static_cast<Eigen::Index>(j);
    Eigen::MatrixXd a(rows, static_cast<Eigen::Index>(taps));
    Eigen::VectorXd b(rows);
    for (std::size_t ri = 0; ri < keep.size(); ++ri) {
      const std::size_t k = keep[ri];
      const auto r = static_cast<Eigen::Index>(ri);
      const double y0 = measured[k][jj];
      for (std::size_t i = 1; i <= future_taps; ++i) {
        a(r, static_cast<Eigen::Index>(i - 1)) = measured[k + i][jj] - y0;
      }
      for (std::size_t m = 1; m <= past_taps; ++m) {
        a(r, static_cast<Eigen::Index>(future_taps + m - 1)) = measured[k - m][jj] - y0;
      }
      b[r] = commanded[k][jj] - y0;
    }
    // Ridge term scaled by the data so that it only regularises badly excited directions.
    const double scale = a.squaredNorm() / static_cast<double>(std::max<Eigen::Index>(1, a.cols()));
    Eigen::MatrixXd ata = a.transpose() * a;
    ata.diagonal().array() += ridge * scale;
    const Eigen::VectorXd w = ata.ldlt().solve(a.transpose() * b);
    for (std::size_t i = 0; i < future_taps; ++i) {
      model.future[j][i] = w[static_cast<Eigen::Index>(i)];
    }
    for (std::size_t m = 0; m < past_taps; ++m) {
      model.past[j][m] = w[static_cast<Eigen::Index>(future_taps + m)];
    }
    model.fit_rms_rad[j] = std::sqrt((a * w - b).squaredNorm() / static_cast<double>(rows));
  }
  return model;
}

}  // namespace linetrack::control
