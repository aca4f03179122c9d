#pragma once
/// @file
/// `linetrack identify --from-recording FILE ...`: the feedforward refitted on recorded runs of
/// the task itself (`run --record`, any robot interface), pulled toward the model in use.
///
/// Why: a model identified on the multisine about the start pose fits the arm there; along a
/// path the arm's inertia and coupling change (the MuJoCo arm at 0.9 m/s: 0.18 mm mean path error
/// with the multisine's model, docs/feedforward.md). The recorded commands and joint samples of
/// the task are the same evidence the adaptive feedforward fits online (the same rows and
/// normal equations), here over whole runs at several speeds and offline.

#include <cstddef>
#include <string>
#include <vector>

#include "linetrack/control/feedforward.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {

struct RecordingEvidence {
  std::string file;
  std::size_t cycles = 0;
  std::size_t rows = 0;  ///< regression rows (windows of consecutive usable cycles)
};

struct RefitResult {
  control::FeedforwardModel model;
  std::vector<RecordingEvidence> files;
  /// RMS residual (rad) per joint on all recordings: the prior (control.feedforward_file) and
  /// the refit.
  std::array<double, control::kJoints> prior_rms_rad{};
  std::array<double, control::kJoints> refit_rms_rad{};
  /// With two or more recordings: fitted without the last, judged on it (NaN otherwise).
  std::array<double, control::kJoints> held_prior_rms_rad{};
  std::array<double, control::kJoints> held_refit_rms_rad{};
  bool held_out = false;
};

/// Refits control.feedforward_file's model with identify.future_taps, past_taps and cross_taps
/// on @p files (the same taps as the model, or a per-joint model given cross taps: its weights
/// kept, the coupling starting at zero), with identify.prior_weight as the pull toward it.
/// Throws ConfigError (a recording of another loop period, taps that differ) and
/// drivers::mcap::FormatError (a bad file), TaskError where the recordings hold too few rows.
RefitResult refit_feedforward(const AppConfig& config, const std::vector<std::string>& files);

}  // namespace linetrack::firmware
