// docs/config.md against the schema (the single definition of every key): the same keys, and
// where the reference writes a plain default or range, the same one. A default the reference
// writes as a formula ("min(0.02, period/4)", "`loop.priority` - 5") or a range it describes in
// words ("a SocketCAN interface") is not compared; the counts of both are reported.
#include <gtest/gtest.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {
namespace {

struct DocRow {
  int line = 0;
  std::string default_text;
  std::string range_text;
};

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t");
  const auto e = s.find_last_not_of(" \t");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

std::string unquote(const std::string& s) {
  return s.size() >= 2 && s.front() == '`' && s.back() == '`' ? s.substr(1, s.size() - 2) : s;
}

/// Every table row of the reference whose first cell is a `key`.
std::map<std::string, DocRow> doc_rows(const std::string& file) {
  std::ifstream in(file);
  std::map<std::string, DocRow> rows;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.rfind("| `", 0) != 0) {
      continue;
    }
    std::vector<std::string> cells;
    std::stringstream ss(line.substr(1));
    std::string cell;
    while (std::getline(ss, cell, '|')) {
      cells.push_back(trim(cell));
    }
    if (cells.size() < 3) {
      continue;
    }
    // A row may document several keys: "`a.b.c`, `d`" (a later key without dots is a sibling
    // of the first), with one default each ("200, 40"), one for all ("0.05 each") or a shared one.
    std::vector<std::string> keys;
    std::vector<std::string> defaults;
    {
      std::stringstream ks(cells[0]);
      std::string k;
      while (std::getline(ks, k, ',')) {
        k = unquote(trim(k));
        if (!keys.empty() && k.find('.') == std::string::npos) {
          k = keys.front().substr(0, keys.front().rfind('.') + 1) + k;
        }
        keys.push_back(k);
      }
      std::stringstream ds(cells[1]);
      std::string d;
      while (std::getline(ds, d, ',')) {
        defaults.push_back(trim(d));
      }
    }
    for (std::size_t i = 0; i < keys.size(); ++i) {
      std::string d = cells[1];
      if (keys.size() > 1 && defaults.size() == keys.size()) {
        d = defaults[i];
      } else if (keys.size() > 1 && d.size() > 5 && d.substr(d.size() - 5) == " each") {
        d = d.substr(0, d.size() - 5);
      }
      EXPECT_EQ(rows.count(keys[i]), 0U)
          << file << ":" << n << ": '" << keys[i] << "' documented twice";
      rows[keys[i]] = DocRow{n, d, cells[2]};
    }
  }
  return rows;
}

/// A number as the reference writes it ("1e-4", "inf", "4 MiB"); nullopt if it is not one.
std::optional<double> doc_number(std::string t) {
  t = trim(t);
  double scale = 1.0;
  if (t.size() > 4 && t.substr(t.size() - 4) == " MiB") {
    scale = 1024.0 * 1024.0;
    t = t.substr(0, t.size() - 4);
  }
  if (t == "inf") {
    return std::numeric_limits<double>::infinity();
  }
  if (t == "-inf") {
    return -std::numeric_limits<double>::infinity();
  }
  // A plain decimal number, whole: from_chars (no std::regex: GCC 12 warns falsely inside it
  // under the sanitizers' -O1, and -Werror makes that a build failure).
  const bool plain = !t.empty() && std::all_of(t.begin(), t.end(), [](char ch) {
    return (ch >= '0' && ch <= '9') || ch == '-' || ch == '+' || ch == '.' || ch == 'e' ||
           ch == 'E';
  });
  double v = 0.0;
  const auto [p, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  if (!plain || ec != std::errc() || p != t.data() + t.size()) {
    return std::nullopt;
  }
  return v * scale;
}

bool same(double a, double b) {
  return a == b || std::abs(a - b) <= 1e-12 * std::max(std::abs(a), std::abs(b));
}

struct Counts {
  int defaults_compared = 0;
  int defaults_not_compared = 0;
  int ranges_compared = 0;
  int ranges_not_compared = 0;
};

/// The documented default of @p k: compared if the reference writes a literal.
void check_default(const ConfigKey& k, const DocRow& d, const std::string& where, Counts& n) {
  const std::string t = unquote(d.default_text);
  if (t == "required" || k.required) {
    EXPECT_EQ(t == "required", k.required) << where << ": the reference says '" << d.default_text
                                           << "', the schema " << k.default_text();
    ++n.defaults_compared;
    return;
  }
  if ((k.type == "bool" && (t == "true" || t == "false")) || k.type == "integer|auto") {
    EXPECT_EQ(t, k.default_text()) << where;
    ++n.defaults_compared;
    return;
  }
  if (k.type == "string" && d.default_text.front() == '`') {
    EXPECT_EQ(t, k.string_default) << where;
    ++n.defaults_compared;
    return;
  }
  if (k.type == "numbers" && t.size() >= 2 && t.front() == '[' && t.back() == ']') {
    std::vector<double> v;
    std::stringstream ss(t.substr(1, t.size() - 2));
    std::string e;
    bool plain = true;
    while (std::getline(ss, e, ',')) {
      const auto x = doc_number(e);
      plain = plain && x.has_value();
      v.push_back(x.value_or(0.0));
    }
    if (plain) {
      EXPECT_EQ(v.size(), k.numbers_default.size()) << where;
      for (std::size_t i = 0; i < v.size() && i < k.numbers_default.size(); ++i) {
        EXPECT_TRUE(same(v[i], k.numbers_default[i]))
            << where << ": default[" << i << "] documented " << v[i] << ", schema "
            << k.numbers_default[i];
      }
      ++n.defaults_compared;
      return;
    }
  }
  if ((k.type == "number" || k.type == "integer") && doc_number(t)) {
    EXPECT_TRUE(same(*doc_number(t), k.number_default))
        << where << ": default documented " << t << ", schema " << k.default_text();
    ++n.defaults_compared;
    return;
  }
  ++n.defaults_not_compared;
}

/// The documented range of @p k: compared if the reference writes "[a, b]", "(a, b]" or
/// "a..b" (optionally followed by " x N" or ", ..." words after the interval).
void check_range(const ConfigKey& k, const DocRow& d, const std::string& where, Counts& n) {
  const std::string t = d.range_text;
  if (k.type == "bool") {
    EXPECT_EQ(t, "bool") << where;
    ++n.ranges_compared;
    return;
  }
  if (k.type != "number" && k.type != "integer" && k.type != "numbers" &&
      k.type != "integer|auto") {
    ++n.ranges_not_compared;
    return;
  }
  // "[a, b]" or "(a, b]", optionally " x N", optionally ", words"; or "a..b[, words]".
  std::optional<double> lo;
  std::optional<double> hi;
  bool lo_open = false;
  if (!t.empty() && (t.front() == '[' || t.front() == '(')) {
    const auto comma = t.find(", ");
    const auto close = t.find_first_of("])", 1);
    if (comma != std::string::npos && close != std::string::npos && comma < close) {
      lo = doc_number(t.substr(1, comma - 1));
      hi = doc_number(t.substr(comma + 2, close - comma - 2));
      lo_open = t.front() == '(';
      std::string rest = t.substr(close + 1);
      if (rest.rfind(" x ", 0) == 0) {
        const std::string count = rest.substr(3, rest.find(',') - 3);
        if (k.type == "numbers") {
          EXPECT_EQ(std::stoul(count), k.size) << where << ": list length";
        }
        rest = rest.find(',') == std::string::npos ? "" : rest.substr(rest.find(','));
      }
      if (!rest.empty() && rest.front() != ',') {
        lo.reset();  // more than an interval: not compared
      }
    }
  } else if (const auto dots = t.find(".."); dots != std::string::npos) {
    const auto end = t.find(',', dots);
    lo = doc_number(t.substr(0, dots));
    hi = doc_number(
        t.substr(dots + 2, end == std::string::npos ? std::string::npos : end - dots - 2));
  }
  if (!lo || !hi) {
    ++n.ranges_not_compared;
    return;
  }
  EXPECT_TRUE(same(*lo, k.range.min) && same(*hi, k.range.max) && lo_open == k.range.min_exclusive)
      << where << ": range documented " << t << ", schema " << k.range_text();
  ++n.ranges_compared;
}

TEST(ConfigReference, DocumentsEveryKeyOfTheSchemaAsTheSchemaDefinesIt) {
  const std::string src = LINETRACK_SOURCE_DIR;
  const std::string doc = src + "/docs/config.md";
  const std::vector<ConfigKey> schema = config_schema(src + "/config/sim-paper.yaml");
  const std::map<std::string, DocRow> rows = doc_rows(doc);
  ASSERT_GT(schema.size(), 100U);
  Counts n;
  std::set<std::string> keys;
  for (const ConfigKey& k : schema) {
    keys.insert(k.key);
    const auto it = rows.find(k.key);
    if (it == rows.end()) {
      ADD_FAILURE() << doc << ": key '" << k.key << "' (" << k.type << ", default "
                    << k.default_text() << ", " << k.range_text() << ") is not documented";
      continue;
    }
    const std::string where = doc + ":" + std::to_string(it->second.line) + ": '" + k.key + "'";
    check_default(k, it->second, where, n);
    check_range(k, it->second, where, n);
  }
  for (const auto& [key, row] : rows) {
    EXPECT_EQ(keys.count(key), 1U) << doc << ":" << row.line << ": '" << key
                                   << "' is documented but the schema has no such key";
  }
  RecordProperty("defaults_compared", n.defaults_compared);
  RecordProperty("defaults_not_compared", n.defaults_not_compared);
  RecordProperty("ranges_compared", n.ranges_compared);
  RecordProperty("ranges_not_compared", n.ranges_not_compared);
  std::printf("%zu keys; defaults compared %d (not: %d), ranges compared %d (not: %d)\n",
              schema.size(), n.defaults_compared, n.defaults_not_compared, n.ranges_compared,
              n.ranges_not_compared);
  // Most of the reference is plain values: a change that made it unreadable to this test
  // would otherwise pass unnoticed.
  EXPECT_GT(n.defaults_compared, static_cast<int>(schema.size() * 3 / 4));
  EXPECT_GT(n.ranges_compared, static_cast<int>(schema.size() / 2));
}

}  // namespace
}  // namespace linetrack::firmware
