#include "linetrack/firmware/config_reader.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

namespace linetrack::firmware {
namespace {

std::vector<std::string> split_path(const std::string& path) {
  std::vector<std::string> parts;
  std::stringstream ss(path);
  std::string part;
  while (std::getline(ss, part, '.')) {
    parts.push_back(part);
  }
  return parts;
}

std::string format_number(double v) {
  std::ostringstream os;
  os << std::setprecision(12) << v;  // integers in full (4194304, not 4.1943e+06)
  return os.str();
}

std::string range_text(Range r) {
  return std::string(r.min_exclusive ? "(" : "[") + format_number(r.min) + ", " +
         format_number(r.max) + "]";
}

}  // namespace

ConfigReader::ConfigReader(std::string file, const YAML::Node& root,
                           std::map<std::string, std::string> overrides, bool strict)
    : file_(std::move(file)), root_(root), overrides_(std::move(overrides)), strict_(strict) {}

YAML::Node ConfigReader::find(const std::string& path) const {
  YAML::Node cur;
  cur.reset(root_);
  std::string walked;
  for (const std::string& part : split_path(path)) {
    if (!cur.IsMap()) {
      if (strict_ && cur.IsDefined() && !cur.IsNull() && !walked.empty()) {
        // e.g. `sim.truth: ~`: a section given as a scalar must not silently mean "defaults".
        throw ConfigError(where(walked, cur.Mark()) + ": wrong type '" + walked +
                          "': expected a mapping");
      }
      return YAML::Node(YAML::NodeType::Undefined);
    }
    walked = walked.empty() ? part : walked + "." + part;
    const YAML::Node& lookup = cur;  // const operator[] never inserts into the tree
    const YAML::Node next = lookup[part];
    if (!next.IsDefined()) {
      return YAML::Node(YAML::NodeType::Undefined);
    }
    cur.reset(next);
  }
  return cur;
}

std::string ConfigReader::where(const std::string& path, const YAML::Mark& mark) const {
  for (const auto& [key, origin] : overrides_) {
    if (path == key || path.rfind(key + ".", 0) == 0 || path.rfind(key + "[", 0) == 0 ||
        key.rfind(path + ".", 0) == 0) {
      return origin;
    }
  }
  if (mark.is_null()) {
    return file_;
  }
  return file_ + ":" + std::to_string(mark.line + 1) + ":" + std::to_string(mark.column + 1);
}

std::string ConfigReader::where(const std::string& path) const {
  // The node itself, or for a missing key the deepest mapping that exists.
  std::string p = path;
  while (true) {
    const YAML::Node n = find(p);
    if (n.IsDefined()) {
      return where(path, n.Mark());
    }
    const auto dot = p.rfind('.');
    if (dot == std::string::npos) {
      return where(path, root_.Mark());
    }
    p = p.substr(0, dot);
  }
}

void ConfigReader::fail_at(const std::string& path, const YAML::Mark& mark, const std::string& kind,
                           const std::string& what) const {
  throw ConfigError(where(path, mark) + ": " + kind + " '" + path + "': " + what);
}

void ConfigReader::fail(const std::string& path, const std::string& kind,
                        const std::string& what) const {
  throw ConfigError(where(path) + ": " + kind + " '" + path + "': " + what);
}

void ConfigReader::inconsistent(const std::string& path, const std::string& what) const {
  fail(path, "inconsistent value", what);
}

void ConfigReader::out_of_range(const std::string& path, const std::string& what) const {
  fail(path, "out of range", what);
}

double ConfigReader::scalar_number(const std::string& path, const YAML::Node& node,
                                   Range range) const {
  if (!node.IsScalar()) {
    fail_at(path, node.Mark(), "wrong type", "expected a number");
  }
  double v = 0.0;
  try {
    v = node.as<double>();
  } catch (const YAML::Exception&) {
    fail_at(path, node.Mark(), "wrong type", "expected a number, got '" + node.Scalar() + "'");
  }
  if (!std::isfinite(v)) {
    fail_at(path, node.Mark(), "out of range", "must be finite");
  }
  const bool below = range.min_exclusive ? v <= range.min : v < range.min;
  if (below || v > range.max) {
    fail_at(path, node.Mark(), "out of range", format_number(v) + " not in " + range_text(range));
  }
  return v;
}

double ConfigReader::number(const std::string& path, Range range, std::optional<double> fallback) {
  {
    ConfigKey k;
    k.key = path;
    k.type = "number";
    k.required = !fallback.has_value();
    k.number_default = fallback.value_or(0.0);
    k.range = range;
    learn(std::move(k));
  }
  const YAML::Node n = find(path);
  if (!n.IsDefined()) {
    if (fallback) {
      return *fallback;
    }
    if (!strict_) {
      return std::isfinite(range.min) ? range.min : 0.0;
    }
    fail(path, "missing key", "required (a number in " + range_text(range) + ")");
  }
  if (!strict_) {
    try {
      return n.as<double>();
    } catch (const YAML::Exception&) {
      return 0.0;
    }
  }
  return scalar_number(path, n, range);
}

std::optional<std::int64_t> ConfigReader::scalar_integer(const std::string& path,
                                                         const YAML::Node& node, std::int64_t min,
                                                         std::int64_t max,
                                                         const std::string& or_what) const {
  std::int64_t v = 0;
  try {
    if (!node.IsScalar()) {
      throw YAML::Exception(node.Mark(), "not a scalar");
    }
    v = node.as<std::int64_t>();
  } catch (const YAML::Exception&) {
    if (!strict_) {
      return std::nullopt;
    }
    fail_at(path, node.Mark(), "wrong type", "expected an integer" + or_what);
  }
  if (strict_ && (v < min || v > max)) {
    fail_at(path, node.Mark(), "out of range",
            std::to_string(v) + " not in [" + std::to_string(min) + ", " + std::to_string(max) +
                "]" + (or_what.empty() ? "" : " (" + or_what.substr(1) + ")"));
  }
  return v;
}

std::int64_t ConfigReader::integer(const std::string& path, std::int64_t min, std::int64_t max,
                                   std::optional<std::int64_t> fallback) {
  {
    ConfigKey k;
    k.key = path;
    k.type = "integer";
    k.required = !fallback.has_value();
    k.number_default = static_cast<double>(fallback.value_or(0));
    k.range = Range{static_cast<double>(min), static_cast<double>(max)};
    learn(std::move(k));
  }
  const YAML::Node n = find(path);
  if (!n.IsDefined()) {
    if (fallback) {
      return *fallback;
    }
    if (!strict_) {
      return min;
    }
    fail(path, "missing key", "required (an integer)");
  }
  return scalar_integer(path, n, min, max, "").value_or(min);
}

std::optional<std::int64_t> ConfigReader::integer_or_auto(const std::string& path, std::int64_t min,
                                                          std::int64_t max) {
  {
    ConfigKey k;
    k.key = path;
    k.type = "integer|auto";
    k.required = false;
    k.string_default = "auto";
    k.range = Range{static_cast<double>(min), static_cast<double>(max)};
    learn(std::move(k));
  }
  const YAML::Node n = find(path);
  if (!n.IsDefined() || (n.IsScalar() && n.Scalar() == "auto")) {
    return std::nullopt;
  }
  return scalar_integer(path, n, min, max, " or auto");
}

bool ConfigReader::boolean(const std::string& path, std::optional<bool> fallback) {
  {
    ConfigKey k;
    k.key = path;
    k.type = "bool";
    k.required = !fallback.has_value();
    k.number_default = fallback.value_or(false) ? 1.0 : 0.0;
    learn(std::move(k));
  }
  const YAML::Node n = find(path);
  if (!n.IsDefined()) {
    if (fallback) {
      return *fallback;
    }
    if (!strict_) {
      return false;
    }
    fail(path, "missing key", "required (true or false)");
  }
  try {
    if (!n.IsScalar()) {
      throw YAML::Exception(n.Mark(), "not a scalar");
    }
    return n.as<bool>();
  } catch (const YAML::Exception&) {
    if (!strict_) {
      return false;
    }
    fail_at(path, n.Mark(), "wrong type", "expected true or false");
  }
}

std::string ConfigReader::string(const std::string& path, std::optional<std::string> fallback) {
  {
    ConfigKey k;
    k.key = path;
    k.type = "string";
    k.required = !fallback.has_value();
    k.string_default = fallback.value_or(std::string());
    learn(std::move(k));
  }
  const YAML::Node n = find(path);
  if (!n.IsDefined()) {
    if (fallback) {
      return *fallback;
    }
    if (!strict_) {
      return {};
    }
    fail(path, "missing key", "required (a string)");
  }
  if (!n.IsScalar()) {
    if (!strict_) {
      return {};
    }
    fail_at(path, n.Mark(), "wrong type", "expected a string");
  }
  return n.Scalar();
}

std::vector<double> ConfigReader::numbers(const std::string& path, std::size_t size, Range range,
                                          std::optional<std::vector<double>> fallback) {
  {
    ConfigKey k;
    k.key = path;
    k.type = "numbers";
    k.required = !fallback.has_value();
    k.numbers_default = fallback.value_or(std::vector<double>());
    k.range = range;
    k.size = size;
    learn(std::move(k));
  }
  const YAML::Node n = find(path);
  const std::size_t want = size == 0 ? 1 : size;
  if (!n.IsDefined()) {
    if (fallback) {
      return *fallback;
    }
    if (!strict_) {
      return std::vector<double>(want, std::isfinite(range.min) ? range.min : 0.0);
    }
    fail(path, "missing key", "required (a list of " + std::to_string(size) + " numbers)");
  }
  // An empty list only where the key's default is one (an optional list of things: none).
  const bool empty_ok = size == 0 && fallback && fallback->empty();
  if (!n.IsSequence() || (size != 0 && n.size() != size) || (n.size() == 0 && !empty_ok)) {
    if (!strict_) {
      return std::vector<double>(want, 0.0);
    }
    fail_at(path, n.Mark(), "wrong type",
            "expected a list of " +
                (size == 0 ? std::string("numbers") : std::to_string(size) + " numbers"));
  }
  std::vector<double> out;
  for (std::size_t i = 0; i < n.size(); ++i) {
    const std::string p = path + "[" + std::to_string(i) + "]";
    if (!strict_) {
      try {
        out.push_back(n[i].as<double>());
      } catch (const YAML::Exception&) {
        out.push_back(0.0);
      }
      continue;
    }
    out.push_back(scalar_number(p, n[i], range));
  }
  return out;
}

std::vector<std::array<double, 2>> ConfigReader::points(const std::string& path,
                                                        std::size_t min_size) {
  {
    ConfigKey k;
    k.key = path;
    k.type = "points";
    k.size = min_size;
    learn(std::move(k));
  }
  const YAML::Node n = find(path);
  if (!n.IsDefined()) {
    if (!strict_) {
      return {};
    }
    fail(path, "missing key", "required (a list of [x, y] points)");
  }
  if (!n.IsSequence() || n.size() < min_size) {
    if (!strict_) {
      return {};
    }
    fail_at(path, n.Mark(), "wrong type",
            "expected a list of at least " + std::to_string(min_size) + " [x, y] points");
  }
  std::vector<std::array<double, 2>> out;
  for (std::size_t i = 0; i < n.size(); ++i) {
    const std::string p = path + "[" + std::to_string(i) + "]";
    const YAML::Node e = n[i];
    if (!e.IsSequence() || e.size() != 2) {
      if (!strict_) {
        return {};
      }
      fail_at(p, e.Mark(), "wrong type", "expected a point [x, y]");
    }
    if (!strict_) {
      continue;
    }
    out.push_back({scalar_number(p + "[0]", e[0], {}), scalar_number(p + "[1]", e[1], {})});
  }
  return out;
}

void ConfigReader::check_unknown(const YAML::Node& node, const std::string& prefix) const {
  if (!node.IsMap()) {
    return;
  }
  std::set<std::string> seen;
  for (const auto& kv : node) {
    const std::string key = kv.first.Scalar();
    const std::string path = prefix.empty() ? key : prefix + "." + key;
    if (!seen.insert(key).second) {
      throw ConfigError(where(path, kv.first.Mark()) + ": duplicate key '" + path + "'");
    }
    if (known_.count(path) != 0) {
      continue;
    }
    if (const auto m = moved_.find(path); m != moved_.end()) {
      throw ConfigError(where(path, kv.first.Mark()) + ": moved key '" + path + "': it is now '" +
                        m->second + "'");
    }
    bool is_parent = false;
    for (auto it = known_.lower_bound(path + ".");
         it != known_.end() && it->rfind(path + ".", 0) == 0; ++it) {
      is_parent = true;
      break;
    }
    if (!is_parent) {
      throw ConfigError(where(path, kv.first.Mark()) + ": unknown key '" + path + "'");
    }
    check_unknown(kv.second, path);
  }
}

void ConfigReader::moved(const std::string& old_path, const std::string& new_path) {
  moved_[old_path] = new_path;
}

bool ConfigReader::learn(ConfigKey k) {
  if (!known_.insert(k.key).second) {
    return false;
  }
  keys_.push_back(std::move(k));
  return true;
}

std::string ConfigKey::default_text() const {
  if (required) {
    return "required";
  }
  if (type == "bool") {
    return number_default != 0.0 ? "true" : "false";
  }
  if (type == "string" || type == "integer|auto") {
    return string_default;
  }
  if (type == "numbers") {
    std::string t = "[";
    for (std::size_t i = 0; i < numbers_default.size(); ++i) {
      t += (i > 0 ? ", " : "") + format_number(numbers_default[i]);
    }
    return t + "]";
  }
  return format_number(number_default);
}

std::string ConfigKey::range_text() const {
  if (type == "number" || type == "numbers" || type == "integer" || type == "integer|auto") {
    std::string t = ::linetrack::firmware::range_text(range);
    if (type == "numbers") {
      t += size == 0 ? " each" : " x " + std::to_string(size);
    }
    return t;
  }
  if (type == "points") {
    return ">= " + std::to_string(size) + " points";
  }
  return type;
}

void ConfigReader::check_unknown_keys() const {
  if (!root_.IsMap()) {
    throw ConfigError(file_ + ": wrong type '': the configuration must be a mapping");
  }
  check_unknown(root_, "");
}

YAML::Node load_yaml_with_overrides(const std::string& file,
                                    const std::vector<std::string>& overrides,
                                    std::map<std::string, std::string>& origins) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) {
    // Checked here: yaml-cpp leaks a buffer when asked to read a directory.
    throw ConfigError(file + ": cannot read: not a regular file");
  }
  std::ifstream in(file);
  if (!in) {
    throw ConfigError(file + ": cannot open the configuration file");
  }
  YAML::Node root;
  try {
    root = YAML::LoadFile(file);
  } catch (const YAML::ParserException& e) {
    throw ConfigError(file + ":" + std::to_string(e.mark.line + 1) + ":" +
                      std::to_string(e.mark.column + 1) + ": syntax error: " + e.msg);
  } catch (const std::exception& e) {
    throw ConfigError(file + ": cannot read: " + e.what());
  }
  if (!root.IsMap()) {
    throw ConfigError(file + ":1:1: wrong type '': the configuration must be a mapping");
  }
  for (const std::string& arg : overrides) {
    const std::string origin = "--set " + arg;
    const auto eq = arg.find('=');
    if (eq == std::string::npos || eq == 0) {
      throw ConfigError(origin + ": expected key.path=value");
    }
    const std::string key = arg.substr(0, eq);
    if (key.back() == '.' || key.find("..") != std::string::npos) {
      throw ConfigError(origin + ": empty key segment in '" + key + "'");
    }
    if (eq + 1 == arg.size()) {
      throw ConfigError(origin + ": empty value for '" + key + "'");
    }
    YAML::Node value;
    try {
      value = YAML::Load(arg.substr(eq + 1));
    } catch (const YAML::ParserException& e) {
      throw ConfigError(origin + ": syntax error in the value: " + e.msg);
    }
    const std::vector<std::string> parts = split_path(key);
    YAML::Node cur;
    cur.reset(root);
    for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
      if (parts[i].empty()) {
        throw ConfigError(origin + ": empty key segment in '" + key + "'");
      }
      YAML::Node next = cur[parts[i]];
      if (next.IsDefined() && !next.IsMap()) {
        throw ConfigError(origin + ": wrong type '" + key + "': '" + parts[i] +
                          "' is not a mapping");
      }
      if (!next.IsDefined()) {
        cur[parts[i]] = YAML::Node(YAML::NodeType::Map);
        next.reset(cur[parts[i]]);
      }
      cur.reset(next);
    }
    cur[parts.back()] = value;
    origins[key] = origin;
  }
  return root;
}

}  // namespace linetrack::firmware
