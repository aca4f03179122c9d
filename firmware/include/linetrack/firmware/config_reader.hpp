#pragma once
/// @file
/// Schema-driven access to a YAML configuration with error messages that name the file, line,
/// column and key path (or the --set argument). Used at setup only: errors are exceptions.

#include <yaml-cpp/yaml.h>

#include <array>
#include <cstdint>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace linetrack::firmware {

/// Root of the setup-time error hierarchy: bad configuration (exit code 2).
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Range {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool min_exclusive = false;
};

/// A key as the schema defines it: its type, default (none: required), and range. The single
/// source of the key reference: `linetrack schema` prints it, a test holds docs/config.md to it.
struct ConfigKey {
  std::string key;
  std::string type;  ///< number, integer, bool, string, numbers (a list), points, integer|auto
  bool required = true;
  double number_default = 0.0;          ///< number, integer, bool (0/1)
  std::vector<double> numbers_default;  ///< numbers
  std::string string_default;           ///< string
  Range range;                          ///< number, numbers (integer: min/max)
  std::size_t size = 0;                 ///< numbers: list length (0: any); points: minimum
  [[nodiscard]] std::string default_text() const;
  [[nodiscard]] std::string range_text() const;
};

/// Reads typed values by dotted key path. In recording mode (strict = false) it never throws and
/// only learns which keys the schema knows; the strict pass then reports the first problem.
class ConfigReader {
 public:
  ConfigReader(std::string file, const YAML::Node& root,
               std::map<std::string, std::string> overrides, bool strict);

  double number(const std::string& path, Range range, std::optional<double> fallback = {});
  std::int64_t integer(const std::string& path, std::int64_t min, std::int64_t max,
                       std::optional<std::int64_t> fallback = {});
  /// An integer in [min, max] or the word `auto` (also the default): nullopt for auto.
  std::optional<std::int64_t> integer_or_auto(const std::string& path, std::int64_t min,
                                              std::int64_t max);
  bool boolean(const std::string& path, std::optional<bool> fallback = {});
  std::string string(const std::string& path, std::optional<std::string> fallback = {});
  /// A list of exactly @p size numbers (size 0: any non-empty length, or empty where
  /// @p fallback is the empty list).
  std::vector<double> numbers(const std::string& path, std::size_t size, Range range,
                              std::optional<std::vector<double>> fallback = {});
  /// A list of [x, y] pairs.
  std::vector<std::array<double, 2>> points(const std::string& path, std::size_t min_size);

  /// A key that moved: present in the file (or a --set), it is refused with the key that took
  /// its place, located where it stands (reported by check_unknown_keys, before any value is
  /// used). Not a key of the schema: docs/config.md lists the new one only.
  void moved(const std::string& old_path, const std::string& new_path);

  /// Throws an "inconsistent" error located at @p path.
  [[noreturn]] void inconsistent(const std::string& path, const std::string& what) const;
  /// Throws an "out of range" error located at @p path.
  [[noreturn]] void out_of_range(const std::string& path, const std::string& what) const;

  /// After a recording pass: throws for the first key in the tree the schema does not know.
  void check_unknown_keys() const;

  [[nodiscard]] bool strict() const noexcept { return strict_; }
  /// Every key read so far, in the order the schema first read it.
  [[nodiscard]] const std::vector<ConfigKey>& keys() const noexcept { return keys_; }
  [[nodiscard]] const std::string& file() const noexcept { return file_; }

 private:
  [[nodiscard]] YAML::Node find(const std::string& path) const;
  [[nodiscard]] std::string where(const std::string& path) const;
  [[nodiscard]] std::string where(const std::string& path, const YAML::Mark& mark) const;
  [[noreturn]] void fail(const std::string& path, const std::string& kind,
                         const std::string& what) const;
  [[noreturn]] void fail_at(const std::string& path, const YAML::Mark& mark,
                            const std::string& kind, const std::string& what) const;
  void check_unknown(const YAML::Node& node, const std::string& prefix) const;
  double scalar_number(const std::string& path, const YAML::Node& node, Range range) const;
  /// @p node as an integer in [min, max] (strict: else throws, "expected an integer" +
  /// @p or_what); nullopt where a recording pass cannot read it.
  std::optional<std::int64_t> scalar_integer(const std::string& path, const YAML::Node& node,
                                             std::int64_t min, std::int64_t max,
                                             const std::string& or_what) const;

  std::string file_;
  YAML::Node root_;
  std::map<std::string, std::string> overrides_;  // key path -> "--set k=v"
  bool strict_;
  bool learn(ConfigKey k);  // false if the key was read before
  std::set<std::string> known_;
  std::map<std::string, std::string> moved_;  // old key path -> new key path
  std::vector<ConfigKey> keys_;
};

/// Loads a YAML file and applies `key.path=value` overrides (each value parsed as YAML).
/// Returns the root node and fills @p origins with key path -> argument text.
YAML::Node load_yaml_with_overrides(const std::string& file,
                                    const std::vector<std::string>& overrides,
                                    std::map<std::string, std::string>& origins);

}  // namespace linetrack::firmware
