#pragma once
/// @file
/// The cell configuration: one YAML file per cell setup (config/*.yaml), SI units, validated as
/// a whole before anything starts. docs/config.md documents every key and its default.

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "linetrack/control/feedforward.hpp"
#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/firmware/config_reader.hpp"
#include "linetrack/rt/cycle.hpp"

namespace linetrack::firmware {

/// The excitation run of `linetrack identify`.
struct IdentifyConfig {
  double duration_s = 30.0;
  double amplitude_rad = 0.02;
  double min_frequency_hz = 0.2;
  double max_frequency_hz = 6.0;
  std::size_t future_taps = 6;
  std::size_t past_taps = 2;
  double ridge = 1e-6;
  std::uint64_t seed = 7;
};

struct EvaluationConfig {
  /// Seconds of the cruise phase skipped before errors count (the run-in after acceleration).
  double skip_s = 0.1;
};

struct AppConfig {
  std::string file;
  rt::CycleSetup cycle;  ///< cycle.feedforward is filled by load_feedforward()
  std::string feedforward_file;
  control::JointVector home_joints = control::JointVector::Zero();
  drivers::sim::SimCellConfig sim;
  IdentifyConfig identify;
  EvaluationConfig evaluation;
};

/// Loads and validates @p file with `key.path=value` overrides. Throws ConfigError.
AppConfig load_app_config(const std::string& file, const std::vector<std::string>& overrides);

/// Start joints: inverse kinematics of the reference start pose, seeded by home_joints.
/// Throws ConfigError when the pose is unreachable.
control::JointVector start_joints(const AppConfig& config);

/// Reads an identified feedforward model; checks it against the loop period and look-ahead.
control::FeedforwardModel load_feedforward(const AppConfig& config);

/// Writes an identified model in the format load_feedforward() reads.
void save_feedforward(const std::string& file, const control::FeedforwardModel& model,
                      const std::string& comment);

}  // namespace linetrack::firmware
