#pragma once
/// @file
/// `linetrack replay FILE.mcap`: the recorded driver inputs fed to the same cycle through the
/// replay drivers, on a virtual clock (the recorded ticks), with the recorded parameter sets.
///
/// Bit-exact with the same build and config, because: the cycle is deterministic (IEEE-754
/// double arithmetic in a fixed order, no wall-clock reads, no threads, no uninitialised state);
/// its inputs are exactly what it read when recording (joint samples, frame takes, the pixels
/// of every row it read, the parameter set of each cycle, the start/hold events); the recorded
/// parameter sets stand in for the adaptation thread, whose timing is not reproducible on the
/// wall clock. `--check` compares every output field bit for bit (NaN included).
///
/// With `--set` (a what-if) the same inputs drive a changed controller; the robot does not
/// respond to the new setpoints (the encoders are the recorded ones), so the summary reports
/// what the controller would have commanded, and how far that is from the recorded commands.

#include <cstdint>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

namespace linetrack::firmware {

struct ReplayOptions {
  std::vector<std::string> overrides;  ///< --set, applied after the recorded ones
  bool check = false;
  /// Called with true before a cycle's work (the recorded events, the replay drivers fed, the
  /// step) and with false after it, in the replaying thread (tests count allocations there).
  void (*cycle_hook)(bool) = nullptr;
  /// A progress line on stderr while replaying, when stderr is a terminal.
  bool progress = true;
};

struct ReplayDifference {
  std::int64_t tick = 0;
  std::string field;
  std::string recorded;
  std::string replayed;
};

struct ReplaySummary {
  std::string file;
  std::string recorded_build;
  bool same_build = true;
  std::uint64_t cycles = 0;
  std::uint64_t frames = 0;
  std::uint64_t rows_ok = 0;
  std::uint64_t rows_failed = 0;
  std::uint64_t rows_missing = 0;  ///< rows read that the recording does not hold
  std::uint64_t setpoints_limited = 0;
  std::uint64_t ik_failures = 0;
  double mean_measured_pixel_error_px = 0.0;
  double max_measured_pixel_error_px = 0.0;
  double max_command_change_rad = 0.0;  ///< |replayed - recorded| over joints and cycles
  double mean_command_change_rad = 0.0;
  std::uint64_t recorded_cycles_dropped = 0;
  std::uint64_t recorded_frames_dropped = 0;
  /// Frames the cycles got whose pixels the recording does not hold (the recorder's frame ring
  /// was full: on the wall clock the loop never waits for the recorder).
  std::uint64_t frames_without_pixels = 0;
  /// From this tick on the recording lacks an input the cycle had (a dropped cycle or a frame
  /// without pixels): later cycles cannot be reproduced and are not compared.
  std::optional<std::int64_t> inputs_incomplete_from_tick;
  std::string inputs_incomplete_reason;
  bool checked = false;
  std::uint64_t checked_cycles = 0;    ///< compared bit for bit
  std::uint64_t unchecked_cycles = 0;  ///< from inputs_incomplete_from_tick on
  std::uint64_t differing_cycles = 0;
  std::optional<ReplayDifference> first_difference;
  /// The whole replay (opening, reading, decoding, the cycles, the check), steady clock.
  double wall_s = 0.0;
  std::uint64_t peak_rss_bytes = 0;           ///< the process's peak resident memory so far
  std::uint64_t reader_high_water_bytes = 0;  ///< the most the recording reader buffered at once
  std::uint64_t file_bytes = 0;
  double simulated_s = 0.0;
  double realtime_factor = 0.0;
};

/// Streams the file (memory bounded by its largest chunk). Throws drivers::mcap::FormatError or
/// ConfigError on bad input (exit code 2).
ReplaySummary replay(const std::string& file, const ReplayOptions& options);
/// The process's peak resident memory (getrusage), bytes.
std::uint64_t peak_rss_bytes() noexcept;
void print_replay_text(std::ostream& os, const ReplaySummary& s);
void print_replay_json(std::ostream& os, const ReplaySummary& s);

}  // namespace linetrack::firmware
