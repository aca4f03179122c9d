#pragma once
/// @file
/// The adaptive feedforward (the seed's "adaptive Vorsteuerung", refs [3, 4]): refits the
/// lower level's FIR inverse model (control/feedforward.hpp) from the loop's own commanded and
/// measured joints while it tracks, in the adaptation thread, and decides when a refitted model
/// is published to the loop (through its own lock-free double buffer, beside the calibration).
///
/// @par Update law (per joint, every update_every_s)
/// The newest window_s of samples (u: sent, y: measured; only spans where the robot took every
/// command: no hold, no missing sample) form the inverse model's normal equations. The older
/// (1 - holdout_fraction) of them refit the weights with a pull toward the model in use:
///   w' = argmin |A w - b|^2 + lambda s |w - w_now|^2,  s = trace(A^T A) / taps
/// (refine_feedforward_joint), so that what smooth tracking does not excite stays where it was.
/// The step is then scaled as a whole so that no weight moves more than max_step.
///
/// @par Guard rails (a candidate that fails one is not published; each is counted)
/// - excitation: a joint whose one-period increments in the window have an RMS below
///   min_excitation_rad is not refitted (its data say nothing about the dynamics);
/// - bounds: the FIR's noise gain 1 + sum |w| at most max_noise_gain (how much of the desired
///   trajectory's high-frequency content it amplifies);
/// - improvement: on the newest holdout_fraction of the window (not fitted on), the candidate
///   must predict the sent commands from the measured joints with an RMS residual at most
///   (1 - min_improvement) x the model in use;
/// - rate: at most one publication per update_every_s.
///
/// @par Last good model
/// A publication is on probation until the next window is complete on data taken with it: there,
/// if it predicts worse than the model before it (by more than divergence_ratio), the model
/// before it is published again (counted as reverted) and the adaptation of that joint waits one
/// window. A stalled adaptation thread publishes nothing: the loop goes on with the last model
/// it was given.

#include <array>
#include <chrono>
#include <cstdint>
#include <vector>

#include "linetrack/control/feedforward.hpp"
#include "linetrack/rt/cycle.hpp"

namespace linetrack::adapt {

struct FeedforwardAdaptationConfig {
  bool enabled = false;
  double window_s = 8.0;
  double update_every_s = 2.0;
  double holdout_fraction = 0.25;
  double prior_weight = 1e-3;  // the schema's default (adapt.feedforward.prior_weight)
  double min_excitation_rad = 2e-5;
  double max_step = 0.5;
  double max_noise_gain = 30.0;
  double min_improvement = 0.05;
  double divergence_ratio = 1.2;
  /// Fault injection (tests): a refitted candidate's weights are scaled by this before the
  /// guard rails (1: none); with `skip_improvement_check` it reaches the loop, so that the
  /// probation's revert can be shown.
  double fault_scale_candidate = 1.0;
  bool fault_skip_improvement_check = false;
};

/// Why a joint's update did or did not publish.
enum class FeedforwardVerdict : std::uint8_t {
  kPublished,
  kTooFewSamples,  ///< a part of the window holds fewer usable rows than 10 x (taps + 1)
  kNoExcitation,
  kOutOfBounds,
  kNoImprovement,
  kOnProbation,
  kReverted,
  kCount
};

const char* to_string(FeedforwardVerdict v) noexcept;

/// One window's figures, for the report of the error over passes.
struct FeedforwardWindow {
  std::int64_t end_tick = 0;
  /// RMS of measured - desired joints over the window's tracking samples (rad), per joint.
  std::array<double, control::kJoints> tracking_rms_rad{};
  /// RMS residual of the model in use on the window (rad), per joint.
  std::array<double, control::kJoints> residual_rms_rad{};
  std::uint64_t model_version = 0;
};

struct FeedforwardAdaptationStats {
  std::uint64_t updates = 0;  ///< windows judged
  std::uint64_t published = 0;
  std::uint64_t reverted = 0;
  std::uint64_t samples = 0;
  std::uint64_t unusable_samples = 0;
  std::array<std::array<std::uint64_t, static_cast<std::size_t>(FeedforwardVerdict::kCount)>,
             control::kJoints>
      verdicts{};
};

class FeedforwardAdaptation {
 public:
  /// @p initial: the identified model the loop starts with (its period must be @p period).
  /// Throws std::invalid_argument on a config out of range.
  FeedforwardAdaptation(const control::FeedforwardModel& initial, std::chrono::nanoseconds period,
                        const FeedforwardAdaptationConfig& config);

  /// Takes one cycle record; true when model() changed and should be published.
  bool consume(const rt::CycleRecord& record);

  [[nodiscard]] const control::FeedforwardModel& model() const noexcept { return model_; }
  [[nodiscard]] const FeedforwardAdaptationStats& stats() const noexcept { return stats_; }
  [[nodiscard]] const std::vector<FeedforwardWindow>& windows() const noexcept { return windows_; }
  [[nodiscard]] const FeedforwardAdaptationConfig& config() const noexcept { return config_; }

 private:
  struct Sample {
    control::JointVector u;
    control::JointVector y;
    control::JointVector qd;
    bool usable = false;
    bool tracking = false;
  };
  bool update(std::int64_t tick);

  FeedforwardAdaptationConfig config_;
  std::size_t window_n_ = 0;
  std::size_t every_n_ = 0;
  control::FeedforwardModel model_;
  /// The model before the last publication, while that one is on probation.
  control::FeedforwardModel previous_;
  std::array<bool, control::kJoints> probation_{};
  std::array<bool, control::kJoints> waiting_{};
  std::vector<Sample> ring_;  // window_n_ samples, oldest at head_ once full
  std::size_t head_ = 0;
  std::size_t filled_ = 0;
  std::size_t since_update_ = 0;
  std::int64_t last_tick_ = -1;
  std::int64_t last_step_ = -1;
  std::uint32_t run_id_ = 0;
  FeedforwardAdaptationStats stats_;
  std::vector<FeedforwardWindow> windows_;
};

}  // namespace linetrack::adapt
