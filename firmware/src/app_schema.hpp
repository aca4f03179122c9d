#pragma once
/// @file
/// The configuration schema (private to firmware/): every key, its type, default and range, read
/// through a ConfigReader. It is the single definition of the keys: `linetrack schema` prints it
/// and tests/firmware/config_doc_test.cpp holds docs/config.md to it.

#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>

#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/config_reader.hpp"

namespace linetrack::firmware {

inline constexpr double kInf = std::numeric_limits<double>::infinity();
inline constexpr Range kPositive{0.0, kInf, true};
inline constexpr Range kNonNegative{0.0, kInf};
inline constexpr Range kAny{};
/// vision.lookahead_steps: auto fills this fraction of the image between the principal row and
/// the last readable row at the programmed speed.
inline constexpr double kAutoLookaheadFill = 0.9;

/// Seconds as the config gives them, in whole nanoseconds (rounded once).
inline std::chrono::nanoseconds to_ns(double s) {
  return std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(s * 1e9)));
}

/// Reads every key. Run once in recording mode (learns the keys, never throws) and once strictly
/// (the first problem throws ConfigError naming file, line and key).
AppConfig read_schema(ConfigReader& r);
/// Relations between keys (strict pass only): throws ConfigError naming the key.
void check_consistency(ConfigReader& r, AppConfig& c);

}  // namespace linetrack::firmware
