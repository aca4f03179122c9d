#include "linetrack/control/feedforward.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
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
  if (model.cross_taps == 0) {
    return u;
  }
  // The coupling: joint j's command from the other joints' windows.
  const auto add_cross = [&](std::ptrdiff_t offset, std::size_t slot) {
    const JointVector dq = desired.at(offset) - q0;
    for (std::size_t j = 0; j < kJoints; ++j) {
      double sum = 0.0;
      for (std::size_t l = 0; l < kJoints; ++l) {
        if (l != j) {
          sum += model.cross[j][l][slot] * dq[static_cast<Eigen::Index>(l)];
        }
      }
      u[static_cast<Eigen::Index>(j)] += sum;
    }
  };
  for (std::size_t i = 1; i <= model.cross_taps; ++i) {
    add_cross(static_cast<std::ptrdiff_t>(i), i - 1);
  }
  for (std::size_t m = 1; m <= model.past_taps; ++m) {
    add_cross(-static_cast<std::ptrdiff_t>(m), kMaxCrossTaps + m - 1);
  }
  return u;
}

namespace {

/// The rows whose window [k - past, k + future] lies inside the run and holds only usable
/// samples.
std::vector<std::size_t> usable_rows(std::size_t n, std::size_t future_taps, std::size_t past_taps,
                                     std::span<const std::uint8_t> usable) {
  std::vector<std::size_t> keep;
  if (n < future_taps + past_taps + 1) {
    return keep;
  }
  const std::size_t first = past_taps;
  const std::size_t last = n - future_taps;  // exclusive
  keep.reserve(last - first);
  std::size_t bad_until = 0;  // the first k whose window no longer holds the last bad sample
  for (std::size_t i = 0; i < n; ++i) {
    if (!usable.empty() && usable[i] == 0) {
      bad_until = i + past_taps + 1;
    }
    // Row k = i - future_taps: its window ends at i.
    if (i >= future_taps + first && i - future_taps < last && i >= bad_until + future_taps) {
      keep.push_back(i - future_taps);
    }
  }
  return keep;
}

/// Joint @p j's regressor row at step k of @p y (joint_weights' order) into @p a.
void fill_row(std::span<const JointVector> y, std::size_t k, std::size_t j, std::size_t future_taps,
              std::size_t past_taps, std::size_t cross_taps,
              Eigen::Ref<Eigen::VectorXd, 0, Eigen::InnerStride<>> a) {
  Eigen::Index c = 0;
  const auto window = [&](std::size_t l, std::size_t future) {
    const auto ll = static_cast<Eigen::Index>(l);
    const double y0 = y[k][ll];
    for (std::size_t i = 1; i <= future; ++i) {
      a[c++] = y[k + i][ll] - y0;
    }
    for (std::size_t m = 1; m <= past_taps; ++m) {
      a[c++] = y[k - m][ll] - y0;
    }
  };
  window(j, future_taps);
  if (cross_taps > 0) {
    for (std::size_t l = 0; l < kJoints; ++l) {
      if (l != j) {
        window(l, cross_taps);
      }
    }
  }
}

void check_taps(std::size_t future_taps, std::size_t past_taps, std::size_t cross_taps) {
  if (future_taps > kMaxFutureTaps || past_taps > kMaxPastTaps || cross_taps > kMaxCrossTaps ||
      cross_taps > future_taps) {
    throw std::invalid_argument("too many feedforward taps");
  }
}

double residual_rms(const Eigen::VectorXd& w, const FeedforwardNormal& n) {
  if (n.rows == 0) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  // |A w - b|^2 = w^T A^T A w - 2 w^T A^T b + b^T b (clamped: rounding can make it negative).
  const double ss = w.dot(n.ata * w) - 2.0 * w.dot(n.atb) + n.btb;
  return std::sqrt(std::max(0.0, ss) / static_cast<double>(n.rows));
}

/// Solves (A^T A + lambda s I) w = A^T b + lambda s w0, s = trace(A^T A) / taps: the ridge
/// scaled by the data, so that it only holds badly excited directions (at w0).
Eigen::VectorXd solve_regularised(const FeedforwardNormal& n, const Eigen::VectorXd& w0,
                                  double lambda) {
  const auto taps = n.ata.rows();
  const double scale = n.ata.trace() / static_cast<double>(std::max<Eigen::Index>(1, taps));
  Eigen::MatrixXd m = n.ata;
  m.diagonal().array() += lambda * scale;
  return m.ldlt().solve(n.atb + lambda * scale * w0);
}

}  // namespace

std::vector<double> cross_weights(const FeedforwardModel& m, std::size_t j) {
  std::vector<double> w;
  if (m.cross_taps == 0) {
    return w;
  }
  w.reserve((kJoints - 1) * (m.cross_taps + m.past_taps));
  for (std::size_t l = 0; l < kJoints; ++l) {
    if (l != j) {
      const auto& from = m.cross[j][l];
      w.insert(w.end(), from.begin(), from.begin() + static_cast<std::ptrdiff_t>(m.cross_taps));
      w.insert(w.end(), from.begin() + kMaxCrossTaps,
               from.begin() + static_cast<std::ptrdiff_t>(kMaxCrossTaps + m.past_taps));
    }
  }
  return w;
}

void set_cross_weights(FeedforwardModel& m, std::size_t j, std::span<const double> w) {
  const std::size_t per = m.cross_taps > 0 ? m.cross_taps + m.past_taps : 0;
  if (w.size() != (kJoints - 1) * per) {
    throw std::invalid_argument("the cross weights do not fit the model's taps");
  }
  std::size_t c = 0;
  for (std::size_t l = 0; l < kJoints && per > 0; ++l) {
    if (l == j) {
      continue;
    }
    for (std::size_t i = 0; i < m.cross_taps; ++i) {
      m.cross[j][l][i] = w[c++];
    }
    for (std::size_t i = 0; i < m.past_taps; ++i) {
      m.cross[j][l][kMaxCrossTaps + i] = w[c++];
    }
  }
}

Eigen::VectorXd joint_weights(const FeedforwardModel& m, std::size_t j) {
  const std::vector<double> cross = cross_weights(m, j);
  Eigen::VectorXd w(static_cast<Eigen::Index>(m.future_taps + m.past_taps + cross.size()));
  Eigen::Index c = 0;
  for (std::size_t i = 0; i < m.future_taps; ++i) {
    w[c++] = m.future[j][i];
  }
  for (std::size_t i = 0; i < m.past_taps; ++i) {
    w[c++] = m.past[j][i];
  }
  for (const double x : cross) {
    w[c++] = x;
  }
  return w;
}

void set_joint_weights(FeedforwardModel& m, std::size_t j, const Eigen::VectorXd& w) {
  const std::size_t own = m.future_taps + m.past_taps;
  if (w.size() != static_cast<Eigen::Index>(
                      feedforward_joint_weights(m.future_taps, m.past_taps, m.cross_taps))) {
    throw std::invalid_argument("the weights do not fit the model's taps");
  }
  for (std::size_t i = 0; i < m.future_taps; ++i) {
    m.future[j][i] = w[static_cast<Eigen::Index>(i)];
  }
  for (std::size_t i = 0; i < m.past_taps; ++i) {
    m.past[j][i] = w[static_cast<Eigen::Index>(m.future_taps + i)];
  }
  set_cross_weights(
      m, j, std::span<const double>(w.data() + own, static_cast<std::size_t>(w.size()) - own));
}

std::array<FeedforwardNormal, kJoints> feedforward_normal_equations(
    std::span<const JointVector> commanded, std::span<const JointVector> measured,
    std::size_t future_taps, std::size_t past_taps, std::size_t cross_taps,
    std::span<const std::uint8_t> usable) {
  check_taps(future_taps, past_taps, cross_taps);
  if (commanded.size() != measured.size()) {
    throw std::invalid_argument("commanded and measured runs differ in length");
  }
  if (!usable.empty() && usable.size() != measured.size()) {
    throw std::invalid_argument("the usable mask differs in length from the run");
  }
  const std::size_t taps = feedforward_joint_weights(future_taps, past_taps, cross_taps);
  const std::vector<std::size_t> keep =
      usable_rows(measured.size(), future_taps, past_taps, usable);
  std::array<FeedforwardNormal, kJoints> out;
  Eigen::VectorXd a(static_cast<Eigen::Index>(taps));
  for (std::size_t j = 0; j < kJoints; ++j) {
    const auto jj = static_cast<Eigen::Index>(j);
    FeedforwardNormal& n = out[j];
    n.ata = Eigen::MatrixXd::Zero(a.size(), a.size());
    n.atb = Eigen::VectorXd::Zero(a.size());
    for (const std::size_t k : keep) {
      fill_row(measured, k, j, future_taps, past_taps, cross_taps, a);
      const double b = commanded[k][jj] - measured[k][jj];
      n.ata.selfadjointView<Eigen::Lower>().rankUpdate(a);
      n.atb += b * a;
      n.btb += b * b;
    }
    n.ata = n.ata.selfadjointView<Eigen::Lower>();
    n.rows = keep.size();
  }
  return out;
}

double feedforward_residual_rms(const FeedforwardModel& model, std::size_t joint,
                                const FeedforwardNormal& normal) noexcept {
  try {
    return residual_rms(joint_weights(model, joint), normal);
  } catch (...) {  // allocation failure only
    return std::numeric_limits<double>::quiet_NaN();
  }
}

FeedforwardModel refine_feedforward_joint(const FeedforwardModel& prior, std::size_t joint,
                                          const FeedforwardNormal& normal, double prior_weight) {
  if (joint >= kJoints ||
      normal.ata.rows() != static_cast<Eigen::Index>(feedforward_joint_weights(
                               prior.future_taps, prior.past_taps, prior.cross_taps))) {
    throw std::invalid_argument("the normal equations do not fit the model's taps");
  }
  FeedforwardModel m = prior;
  const Eigen::VectorXd w = solve_regularised(normal, joint_weights(prior, joint), prior_weight);
  set_joint_weights(m, joint, w);
  m.fit_rms_rad[joint] = residual_rms(w, normal);
  return m;
}

FeedforwardModel identify_feedforward(std::span<const JointVector> commanded,
                                      std::span<const JointVector> measured,
                                      std::chrono::nanoseconds period, std::size_t future_taps,
                                      std::size_t past_taps, std::size_t cross_taps, double ridge,
                                      std::span<const std::uint8_t> usable) {
  check_taps(future_taps, past_taps, cross_taps);
  if (commanded.size() != measured.size()) {
    throw std::invalid_argument("commanded and measured runs differ in length");
  }
  const std::size_t taps = feedforward_joint_weights(future_taps, past_taps, cross_taps);
  if (measured.size() < past_taps + future_taps + 10 * (taps + 1)) {
    throw std::invalid_argument("excitation run too short for the requested taps");
  }
  if (!usable.empty() && usable.size() != measured.size()) {
    throw std::invalid_argument("the usable mask differs in length from the run");
  }
  const std::vector<std::size_t> keep =
      usable_rows(measured.size(), future_taps, past_taps, usable);
  if (keep.size() < 10 * (taps + 1)) {
    throw std::invalid_argument("too few usable samples in the excitation run for the taps");
  }
  FeedforwardModel model;
  model.period = period;
  model.future_taps = future_taps;
  model.past_taps = past_taps;
  model.cross_taps = cross_taps;
  model.samples = keep.size();
  const auto rows = static_cast<Eigen::Index>(keep.size());
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(taps));
  for (std::size_t j = 0; j < kJoints; ++j) {
    const auto jj = static_cast<Eigen::Index>(j);
    // The rows themselves (not only their sums): the fit's residual from them is exact where
    // the normal equations' form would lose it to cancellation.
    Eigen::MatrixXd a(rows, static_cast<Eigen::Index>(taps));
    Eigen::VectorXd b(rows);
    for (std::size_t ri = 0; ri < keep.size(); ++ri) {
      const std::size_t k = keep[ri];
      const auto r = static_cast<Eigen::Index>(ri);
      fill_row(measured, k, j, future_taps, past_taps, cross_taps, a.row(r).transpose());
      b[r] = commanded[k][jj] - measured[k][jj];
    }
    FeedforwardNormal n;
    n.ata = a.transpose() * a;
    n.atb = a.transpose() * b;
    n.btb = b.squaredNorm();
    n.rows = keep.size();
    const Eigen::VectorXd w = solve_regularised(n, zero, ridge);
    set_joint_weights(model, j, w);
    model.fit_rms_rad[j] = std::sqrt((a * w - b).squaredNorm() / static_cast<double>(rows));
  }
  return model;
}

}  // namespace linetrack::control
