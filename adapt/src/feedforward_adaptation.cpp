#include "linetrack/adapt/feedforward_adaptation.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>

namespace linetrack::adapt {

namespace {

void require(bool ok, const char* what) {
  if (!ok) {
    throw std::invalid_argument(std::string("adaptive feedforward: ") + what);
  }
}

double noise_gain(const control::FeedforwardModel& m, std::size_t j) {
  return 1.0 + control::joint_weights(m, j).cwiseAbs().sum();
}

void copy_joint(control::FeedforwardModel& to, const control::FeedforwardModel& from,
                std::size_t j) {
  to.future[j] = from.future[j];
  to.past[j] = from.past[j];
  to.cross[j] = from.cross[j];
  to.fit_rms_rad[j] = from.fit_rms_rad[j];
}

}  // namespace

const char* to_string(FeedforwardVerdict v) noexcept {
  switch (v) {
    case FeedforwardVerdict::kPublished:
      return "published";
    case FeedforwardVerdict::kTooFewSamples:
      return "too_few_samples";
    case FeedforwardVerdict::kNoExcitation:
      return "no_excitation";
    case FeedforwardVerdict::kOutOfBounds:
      return "out_of_bounds";
    case FeedforwardVerdict::kNoImprovement:
      return "no_improvement";
    case FeedforwardVerdict::kOnProbation:
      return "on_probation";
    case FeedforwardVerdict::kReverted:
      return "reverted";
    case FeedforwardVerdict::kCount:
      break;
  }
  return "unknown";
}

FeedforwardAdaptation::FeedforwardAdaptation(const control::FeedforwardModel& initial,
                                             std::chrono::nanoseconds period,
                                             const FeedforwardAdaptationConfig& config)
    : config_(config), model_(initial), previous_(initial) {
  require(period.count() > 0 && initial.period == period,
          "the model's period differs from the loop's");
  require(initial.future_taps + initial.past_taps > 0, "the model has no taps");
  require(config.update_every_s > 0.0 && config.window_s >= config.update_every_s,
          "window_s must hold at least one update_every_s");
  require(config.holdout_fraction > 0.0 && config.holdout_fraction < 1.0,
          "holdout_fraction must be in (0, 1)");
  require(config.prior_weight > 0.0 && config.max_step > 0.0 && config.max_noise_gain >= 1.0 &&
              config.min_improvement >= 0.0 && config.min_improvement < 1.0 &&
              config.divergence_ratio >= 1.0 && config.min_excitation_rad >= 0.0,
          "a guard rail is out of range");
  const double period_s = static_cast<double>(period.count()) * 1e-9;
  window_n_ = static_cast<std::size_t>(std::llround(config.window_s / period_s));
  every_n_ = static_cast<std::size_t>(std::llround(config.update_every_s / period_s));
  const std::size_t taps = initial.future_taps + initial.past_taps;
  // Each part of the window must overdetermine the fit several times over.
  const auto holdout_n =
      static_cast<std::size_t>(config.holdout_fraction * static_cast<double>(window_n_));
  // A part of n samples holds n - taps rows (each row's window lies inside the part), and
  // must hold ten per weight.
  const std::size_t weights = control::feedforward_joint_weights(
      initial.future_taps, initial.past_taps, initial.cross_taps);
  const std::size_t part_min = 10 * (weights + 1) + taps;
  require(holdout_n >= part_min && window_n_ - holdout_n >= part_min && every_n_ >= part_min,
          "window_s, update_every_s or holdout_fraction too short for the model's taps");
  ring_.resize(window_n_);
  windows_.reserve(1024);
}

bool FeedforwardAdaptation::consume(const rt::CycleRecord& r) {
  if (!config_.enabled) {
    return false;
  }
  Sample s;
  s.u = r.q_command;
  s.y = r.q_measured;
  s.qd = r.q_desired;
  s.tracking = r.motion == rt::Motion::kTrack;
  // Evidence of the plant only where the robot took every command in turn: the same run, the
  // next slot and the next step of the plan (a hold or skipped slot breaks it), a joint sample.
  s.usable = r.robot_status == drivers::DriverStatus::kOk && r.run_id == run_id_ &&
             r.tick == last_tick_ + 1 && r.step == last_step_ + 1;
  run_id_ = r.run_id;
  last_tick_ = r.tick;
  last_step_ = r.step;
  ++stats_.samples;
  stats_.unusable_samples += s.usable ? 0 : 1;
  ring_[head_] = s;
  head_ = (head_ + 1) % window_n_;
  filled_ = std::min(filled_ + 1, window_n_);
  ++since_update_;
  if (filled_ < window_n_ || since_update_ < every_n_) {
    return false;
  }
  since_update_ = 0;
  return update(r.tick);
}

bool FeedforwardAdaptation::update(std::int64_t tick) {
  ++stats_.updates;
  const std::size_t n = window_n_;
  std::vector<control::JointVector> u(n);
  std::vector<control::JointVector> y(n);
  std::vector<std::uint8_t> ok(n);
  FeedforwardWindow report;
  report.end_tick = tick;
  report.model_version = model_.version;
  std::array<double, control::kJoints> sq{};
  std::size_t tracked = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const Sample& s = ring_[(head_ + i) % n];  // chronological
    u[i] = s.u;
    y[i] = s.y;
    ok[i] = s.usable ? 1 : 0;
    if (s.usable && s.tracking) {
      ++tracked;
      for (std::size_t j = 0; j < control::kJoints; ++j) {
        const auto jj = static_cast<Eigen::Index>(j);
        sq[j] += (s.y[jj] - s.qd[jj]) * (s.y[jj] - s.qd[jj]);
      }
    }
  }
  const std::size_t ft = model_.future_taps;
  const std::size_t pt = model_.past_taps;
  const std::size_t ct = model_.cross_taps;
  const auto whole = control::feedforward_normal_equations(u, y, ft, pt, ct, ok);
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    report.tracking_rms_rad[j] = tracked > 0 ? std::sqrt(sq[j] / static_cast<double>(tracked))
                                             : std::numeric_limits<double>::quiet_NaN();
    report.residual_rms_rad[j] = control::feedforward_residual_rms(model_, j, whole[j]);
  }
  windows_.push_back(report);

  const auto span_of = [&](std::size_t from, std::size_t to) {
    return std::pair{std::span<const control::JointVector>(u).subspan(from, to - from),
                     std::span<const control::JointVector>(y).subspan(from, to - from)};
  };
  const auto mask_of = [&](std::size_t from, std::size_t to) {
    return std::span<const std::uint8_t>(ok).subspan(from, to - from);
  };
  // Probation: the newest update_every_s were all taken with the last publication.
  const auto [pu, py] = span_of(n - every_n_, n);
  const auto recent =
      control::feedforward_normal_equations(pu, py, ft, pt, ct, mask_of(n - every_n_, n));
  const auto holdout_n =
      static_cast<std::size_t>(config_.holdout_fraction * static_cast<double>(n));
  const std::size_t split = n - holdout_n;
  const auto [fu, fy] = span_of(0, split);
  const auto fit = control::feedforward_normal_equations(fu, fy, ft, pt, ct, mask_of(0, split));
  const auto [hu, hy] = span_of(split, n);
  const auto held = control::feedforward_normal_equations(hu, hy, ft, pt, ct, mask_of(split, n));

  bool changed = false;
  auto count = [this](std::size_t j, FeedforwardVerdict v) {
    ++stats_.verdicts[j][static_cast<std::size_t>(v)];
  };
  const std::size_t min_rows = 10 * (control::feedforward_joint_weights(ft, pt, ct) + 1);
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    if (probation_[j]) {
      probation_[j] = false;
      const double now = control::feedforward_residual_rms(model_, j, recent[j]);
      const double before = control::feedforward_residual_rms(previous_, j, recent[j]);
      // NaN (no usable rows since) keeps the publication: nothing speaks against it.
      if (recent[j].rows >= min_rows && now > config_.divergence_ratio * before) {
        copy_joint(model_, previous_, j);
        waiting_[j] = true;
        ++stats_.reverted;
        count(j, FeedforwardVerdict::kReverted);
        changed = true;
      } else {
        count(j, FeedforwardVerdict::kOnProbation);
      }
      continue;
    }
    if (waiting_[j]) {
      waiting_[j] = false;
      count(j, FeedforwardVerdict::kOnProbation);
      continue;
    }
    // Excitation: the RMS of the joint's one-period increments over the fitted part.
    double inc = 0.0;
    std::size_t m = 0;
    for (std::size_t i = 1; i < split; ++i) {
      if (ok[i] != 0 && ok[i - 1] != 0) {
        const double d =
            y[i][static_cast<Eigen::Index>(j)] - y[i - 1][static_cast<Eigen::Index>(j)];
        inc += d * d;
        ++m;
      }
    }
    if (fit[j].rows < min_rows || held[j].rows < min_rows || m == 0) {
      count(j, FeedforwardVerdict::kTooFewSamples);
      continue;
    }
    if (std::sqrt(inc / static_cast<double>(m)) < config_.min_excitation_rad) {
      count(j, FeedforwardVerdict::kNoExcitation);
      continue;
    }
    control::FeedforwardModel cand =
        control::refine_feedforward_joint(model_, j, fit[j], config_.prior_weight);
    // Rate: the step scaled as a whole so that no weight moves more than max_step (along the
    // line to the refit, on which the fitted residual falls monotonically).
    const Eigen::VectorXd w_now = control::joint_weights(model_, j);
    const Eigen::VectorXd step = control::joint_weights(cand, j) - w_now;
    const double largest = step.cwiseAbs().maxCoeff();
    const double alpha = largest > config_.max_step ? config_.max_step / largest : 1.0;
    control::set_joint_weights(cand, j, config_.fault_scale_candidate * (w_now + alpha * step));
    if (!(noise_gain(cand, j) <= config_.max_noise_gain)) {
      count(j, FeedforwardVerdict::kOutOfBounds);
      continue;
    }
    const double r_cand = control::feedforward_residual_rms(cand, j, held[j]);
    const double r_now = control::feedforward_residual_rms(model_, j, held[j]);
    if (!config_.fault_skip_improvement_check &&
        !(r_cand <= (1.0 - config_.min_improvement) * r_now)) {
      count(j, FeedforwardVerdict::kNoImprovement);
      continue;
    }
    copy_joint(previous_, model_, j);
    copy_joint(model_, cand, j);
    model_.fit_rms_rad[j] = r_cand;
    probation_[j] = true;
    count(j, FeedforwardVerdict::kPublished);
    changed = true;
  }
  if (changed) {
    ++model_.version;
    ++stats_.published;
  }
  return changed;
}

}  // namespace linetrack::adapt
