#pragma once
/// @file
/// State that outlives a run (`state.*`): the calibration the runs learned, kept per cell in
/// `state.dir`, and the recordings there under a size budget.
///
/// The stored calibration holds each parameter with its standard error, when and by which
/// command it was learned: `calibrate` stores the time offset and the scale error, `run --adapt`
/// the rotation about the optical axis; each leaves the others as they were. A set learned for
/// another cell (another configuration file name) or another arm and camera (the nominal
/// kinematics, hand-eye, intrinsics or period differ: the fingerprint) is refused by name.
/// Every write goes to a temporary file that is fsynced, then renamed over the old one (and the
/// directory fsynced): a crash leaves the old file or the new one, never half of one.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include "linetrack/control/calibration.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {

struct StoredParameter {
  bool present = false;
  double value = 0.0;
  double se = 0.0;          ///< standard error; 0: not known
  std::string written_utc;  ///< ISO 8601, e.g. 2026-12-18T17:40:02Z
  std::string source;       ///< the command and configuration that learned it
};

struct StoredCalibration {
  std::string cell;         ///< the configuration's name (its file name without .yaml)
  std::string fingerprint;  ///< nominal_fingerprint() of the configuration it was learned with
  StoredParameter time_offset_s;
  StoredParameter scale_error;
  StoredParameter optical_axis_rotation_rad;
  /// The set to start from: a parameter never learned is the nominal 0.
  [[nodiscard]] control::CalibrationParams params() const;
};

/// The configuration's name: its file name without the extension.
std::string cell_name(const AppConfig& config);
/// A hash (16 hex digits) of what a calibration is relative to: the loop period, the DH
/// parameters, the nominal hand-eye and tool transforms and the camera intrinsics.
std::string nominal_fingerprint(const AppConfig& config);
/// state.dir/CELL.calibration.yaml. Throws ConfigError when state.dir is not set.
std::filesystem::path calibration_state_path(const AppConfig& config);

/// The stored set for this cell, or nothing when none was stored yet. Throws ConfigError for a
/// malformed file (file, line, key) and for a set learned with another cell or arm (by name).
std::optional<StoredCalibration> read_stored_calibration(const AppConfig& config);
/// Writes @p stored atomically (see above). Throws std::runtime_error naming the file.
void write_stored_calibration(const AppConfig& config, const StoredCalibration& stored);
/// Removes the stored set; returns whether there was one.
bool reset_stored_calibration(const AppConfig& config);
/// The stored set, or an empty one for this cell.
StoredCalibration stored_or_new(const AppConfig& config);

/// write, fsync, rename, fsync the directory. Throws std::runtime_error naming the file.
void write_file_atomically(const std::filesystem::path& file, const std::string& text);
/// Now as ISO 8601 UTC.
std::string utc_now();

/// state.dir/recordings/CELL-YYYYmmddTHHMMSSZ.mcap (the directory made). Throws ConfigError
/// when state.dir is not set.
std::filesystem::path new_recording_path(const AppConfig& config);
/// Removes the oldest recordings (*.mcap in state.dir/recordings, by modification time) until
/// their total is within state.recordings_budget_mb, never @p keep (the one being written).
/// Returns the files removed.
std::size_t prune_recordings(const AppConfig& config, const std::filesystem::path& keep);

}  // namespace linetrack::firmware
