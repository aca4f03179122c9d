// The adaptive feedforward on a plant it was not identified on: six second-order lags with a
// dead time (the linear cell's joint model, written out here), the loop's feedforward applied to
// a smooth desired trajectory, its records fed to FeedforwardAdaptation as the adaptation thread
// would, each publication taken into the loop at the next cycle.
#include "linetrack/adapt/feedforward_adaptation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <deque>
#include <numbers>
#include <random>
#include <vector>

namespace linetrack::adapt {
namespace {

using control::FeedforwardModel;
using control::JointVector;
using control::kJoints;

constexpr auto kPeriod = std::chrono::milliseconds(20);
constexpr double kPeriodS = 0.02;

/// Per joint: x'' = w^2 (u(t - dead) - x) - 2 zeta w x', 20 substeps per period.
class Plant {
 public:
  Plant(double bandwidth_hz, double zeta, std::size_t dead_steps)
      : w_(2.0 * std::numbers::pi * bandwidth_hz), zeta_(zeta), dead_(dead_steps) {}
  JointVector y() const { return x_; }
  void step(const JointVector& u) {
    queue_.push_back(u);
    const JointVector target = queue_.size() > dead_ ? queue_.front() : JointVector::Zero();
    if (queue_.size() > dead_) {
      queue_.pop_front();
    }
    constexpr int kSub = 20;
    const double h = kPeriodS / kSub;
    for (int s = 0; s < kSub; ++s) {
      const JointVector a = w_ * w_ * (target - x_) - 2.0 * zeta_ * w_ * v_;
      v_ += h * a;
      x_ += h * v_;
    }
  }

 private:
  double w_;
  double zeta_;
  std::size_t dead_;
  JointVector x_ = JointVector::Zero();
  JointVector v_ = JointVector::Zero();
  std::deque<JointVector> queue_;
};

/// Multisine per joint (0.2-3 Hz), amplitude @p amp rad.
JointVector multisine(double t, double amp, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  JointVector q = JointVector::Zero();
  for (std::size_t j = 0; j < kJoints; ++j) {
    for (int i = 0; i < 8; ++i) {
      const double f = 0.2 * std::pow(15.0, (i + uni(rng)) / 8.0);
      q[static_cast<Eigen::Index>(j)] +=
          amp / 8.0 * std::sin(2.0 * std::numbers::pi * f * t + 2.0 * std::numbers::pi * uni(rng));
    }
  }
  return q;
}

FeedforwardModel identify_on(double bandwidth_hz) {
  Plant p(bandwidth_hz, 0.8, 2);
  const std::size_t n = 1500;
  std::vector<JointVector> u(n);
  std::vector<JointVector> y(n);
  for (std::size_t k = 0; k < n; ++k) {
    u[k] = multisine(static_cast<double>(k) * kPeriodS, 0.02, 7);
    y[k] = p.y();
    p.step(u[k]);
  }
  return control::identify_feedforward(u, y, kPeriod, 6, 2, 0, 1e-6);
}

struct TrackRun {
  std::vector<double> tracking_rms;  // per window, mean over joints
  FeedforwardAdaptationStats stats;
  FeedforwardModel final_model;
  std::vector<FeedforwardModel> published;
};

/// Tracks a smooth trajectory (the desired is known 8 steps ahead, as the upper level gives it)
/// on a 4 Hz plant with the model @p initial, adapting with @p config.
TrackRun track(const FeedforwardModel& initial, const FeedforwardAdaptationConfig& config,
               double seconds, double amplitude = 0.05) {
  Plant plant(4.0, 0.8, 2);
  FeedforwardAdaptation adapt(initial, kPeriod, config);
  FeedforwardModel in_use = initial;
  TrackRun run;
  const auto n = static_cast<std::int64_t>(seconds / kPeriodS);
  for (std::int64_t k = 0; k < n; ++k) {
    control::DesiredWindow w;
    for (std::ptrdiff_t i = -control::DesiredWindow::kPast; i <= control::DesiredWindow::kFuture;
         ++i) {
      w.at(i) = multisine(static_cast<double>(std::max<std::int64_t>(0, k + i)) * kPeriodS,
                          amplitude, 11);
    }
    rt::CycleRecord r;
    r.tick = k;
    r.step = k;
    r.run_id = 0;
    r.q_measured = plant.y();
    r.q_desired = w.at(0);
    r.q_command = control::apply_feedforward_rt(in_use, w);
    r.motion = rt::Motion::kTrack;
    plant.step(r.q_command);
    if (adapt.consume(r)) {
      in_use = adapt.model();
      run.published.push_back(in_use);
    }
  }
  for (const FeedforwardWindow& win : adapt.windows()) {
    double s = 0.0;
    for (const double e : win.tracking_rms_rad) {
      s += e;
    }
    run.tracking_rms.push_back(s / kJoints);
  }
  run.stats = adapt.stats();
  run.final_model = adapt.model();
  return run;
}

FeedforwardAdaptationConfig enabled() {
  FeedforwardAdaptationConfig c;
  c.enabled = true;
  c.prior_weight = 1e-6;  // these plants are exactly linear: let the data decide
  return c;
}

std::uint64_t verdicts(const FeedforwardAdaptationStats& s, FeedforwardVerdict v) {
  std::uint64_t n = 0;
  for (const auto& j : s.verdicts) {
    n += j[static_cast<std::size_t>(v)];
  }
  return n;
}

TEST(FeedforwardAdaptation, AModelOfAnotherPlantConvergesToTracking) {
  // Identified on a 2.5 Hz plant, run on a 4 Hz one: the fixed model leaves a large error.
  const FeedforwardModel wrong = identify_on(2.5);
  const FeedforwardModel right = identify_on(4.0);
  const TrackRun fixed_wrong = track(
      wrong,
      [] {
        FeedforwardAdaptationConfig c = enabled();
        c.min_improvement = 0.999999;  // judged, never published: the windows' errors, fixed model
        return c;
      }(),
      60.0);
  const TrackRun fixed_right = track(
      right,
      [] {
        FeedforwardAdaptationConfig c = enabled();
        c.min_improvement = 0.999999;
        return c;
      }(),
      60.0);
  const TrackRun adapted = track(wrong, enabled(), 60.0);
  ASSERT_FALSE(adapted.tracking_rms.empty());
  EXPECT_EQ(fixed_wrong.stats.published, 0U);
  EXPECT_GT(adapted.stats.published, 0U);
  EXPECT_EQ(adapted.stats.reverted, 0U);
  const double wrong_end = fixed_wrong.tracking_rms.back();
  const double right_end = fixed_right.tracking_rms.back();
  const double adapted_end = adapted.tracking_rms.back();
  RecordProperty("fixed_wrong_rad", std::to_string(wrong_end));
  RecordProperty("fixed_right_rad", std::to_string(right_end));
  RecordProperty("adapted_rad", std::to_string(adapted_end));
  // Most of the way from the wrong model's error to the right one's.
  EXPECT_LT(adapted_end, 0.25 * wrong_end)
      << "fixed wrong " << wrong_end << ", right " << right_end << ", adapted " << adapted_end;
  EXPECT_LT(adapted_end, 3.0 * right_end + 1e-6);
  // And the error over the windows comes down, not up.
  EXPECT_LT(adapted.tracking_rms.back(), adapted.tracking_rms.front());
}

TEST(FeedforwardAdaptation, ARightModelIsLeftAlone) {
  const FeedforwardModel right = identify_on(4.0);
  const TrackRun r = track(right, enabled(), 40.0);
  // Nothing to gain beyond min_improvement: no publication, or ones that keep it as good.
  const TrackRun fixed = track(
      right,
      [] {
        FeedforwardAdaptationConfig c = enabled();
        c.min_improvement = 0.999999;
        return c;
      }(),
      40.0);
  EXPECT_LT(r.tracking_rms.back(), 1.5 * fixed.tracking_rms.back() + 1e-7);
  EXPECT_EQ(r.stats.reverted, 0U);
}

TEST(FeedforwardAdaptation, StandingStillIsNoExcitation) {
  const FeedforwardModel wrong = identify_on(2.5);
  const TrackRun r = track(wrong, enabled(), 30.0, 0.0);
  EXPECT_EQ(r.stats.published, 0U);
  EXPECT_GT(verdicts(r.stats, FeedforwardVerdict::kNoExcitation), 0U);
  EXPECT_EQ(verdicts(r.stats, FeedforwardVerdict::kNoExcitation), r.stats.updates * kJoints);
}

TEST(FeedforwardAdaptation, TheNoiseGainBoundHoldsACandidate) {
  const FeedforwardModel wrong = identify_on(2.5);
  FeedforwardAdaptationConfig c = enabled();
  c.max_noise_gain = 1.0;  // no FIR passes
  const TrackRun r = track(wrong, c, 30.0);
  EXPECT_EQ(r.stats.published, 0U);
  EXPECT_GT(verdicts(r.stats, FeedforwardVerdict::kOutOfBounds), 0U);
}

TEST(FeedforwardAdaptation, ADivergingPublicationIsRevertedToTheLastGoodModel) {
  const FeedforwardModel wrong = identify_on(2.5);
  FeedforwardAdaptationConfig c = enabled();
  // Injected: the candidates come out three times too strong and skip the improvement check
  // and the noise bound, so the first one reaches the loop; on probation it must predict worse
  // and be taken back.
  c.fault_scale_candidate = 3.0;
  c.fault_skip_improvement_check = true;
  c.max_noise_gain = 1e4;  // the bound would hold it: here the probation must
  const TrackRun r = track(wrong, c, 12.0);
  ASSERT_GE(r.published.size(), 2U);
  EXPECT_GT(r.stats.reverted, 0U);
  // The revert is the model before the bad publication, weight for weight.
  const FeedforwardModel& reverted = r.published[1];
  for (std::size_t j = 0; j < kJoints; ++j) {
    EXPECT_EQ(reverted.future[j], wrong.future[j]) << "joint " << j + 1;
    EXPECT_EQ(reverted.past[j], wrong.past[j]) << "joint " << j + 1;
  }
  EXPECT_GT(r.published[1].version, r.published[0].version);
}

TEST(FeedforwardAdaptation, HoldsAndSkippedSlotsAreNotEvidence) {
  const FeedforwardModel wrong = identify_on(2.5);
  FeedforwardAdaptation a(wrong, kPeriod, enabled());
  rt::CycleRecord r;
  for (std::int64_t k = 0; k < 100; ++k) {
    r.tick = k + (k >= 50 ? 3 : 0);  // three slots skipped at 50
    r.step = k;
    a.consume(r);
  }
  // The one after the skip: its slot is not the next one (the windows across it are not fitted).
  EXPECT_EQ(a.stats().unusable_samples, 1U);
  r.run_id = 1;  // a new run: its first sample pairs with nothing before it
  r.tick = 0;
  r.step = 0;
  a.consume(r);
  EXPECT_EQ(a.stats().unusable_samples, 2U);
}

TEST(FeedforwardAdaptation, RefusesAConfigTooShortForItsTaps) {
  const FeedforwardModel m = identify_on(4.0);
  FeedforwardAdaptationConfig c = enabled();
  c.window_s = 1.0;
  c.update_every_s = 1.0;
  EXPECT_THROW(FeedforwardAdaptation(m, kPeriod, c), std::invalid_argument);
  EXPECT_THROW(FeedforwardAdaptation(m, std::chrono::milliseconds(4), enabled()),
               std::invalid_argument);
}

}  // namespace
}  // namespace linetrack::adapt
