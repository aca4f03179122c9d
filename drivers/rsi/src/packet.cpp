#include "linetrack/drivers/rsi/packet.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>

namespace linetrack::drivers::rsi {
namespace {

constexpr std::size_t kMaxAttributes = 16;
constexpr int kMaxDepth = 8;

struct Attr {
  std::string_view name;
  std::string_view value;
};

// A bounded cursor over the datagram: every read checks the end.
struct Cursor {
  const char* begin;
  const char* p;
  const char* end;
  [[nodiscard]] bool at_end() const noexcept { return p >= end; }
  [[nodiscard]] char peek() const noexcept { return p < end ? *p : '\0'; }
  [[nodiscard]] bool starts(std::string_view s) const noexcept {
    return static_cast<std::size_t>(end - p) >= s.size() && std::memcmp(p, s.data(), s.size()) == 0;
  }
  void skip_ws() noexcept {
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n')) {
      ++p;
    }
  }
  [[nodiscard]] std::size_t offset() const noexcept { return static_cast<std::size_t>(p - begin); }
};

bool name_char(char c, bool first) noexcept {
  const bool alpha = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || c == '_';
  return alpha || (!first && ((c >= '0' && c <= '9') || c == '.' || c == '-' || c == ':'));
}

bool read_name(Cursor& c, std::string_view& name) noexcept {
  const char* start = c.p;
  if (c.at_end() || !name_char(*c.p, true)) {
    return false;
  }
  while (c.p < c.end && name_char(*c.p, false)) {
    ++c.p;
  }
  name = std::string_view(start, static_cast<std::size_t>(c.p - start));
  return true;
}

// Attributes up to '>' or '/>' (not consumed). Extra attributes beyond the storage are read
// and dropped (no element we use has more than six).
bool read_attributes(Cursor& c, std::array<Attr, kMaxAttributes>& attrs, std::size_t& n) noexcept {
  n = 0;
  while (true) {
    c.skip_ws();
    if (c.at_end()) {
      return false;
    }
    if (c.peek() == '>' || c.starts("/>")) {
      return true;
    }
    Attr a;
    if (!read_name(c, a.name)) {
      return false;
    }
    c.skip_ws();
    if (c.peek() != '=') {
      return false;
    }
    ++c.p;
    c.skip_ws();
    const char q = c.peek();
    if (q != '"' && q != '\'') {
      return false;
    }
    ++c.p;
    const char* v = c.p;
    while (c.p < c.end && *c.p != q && *c.p != '<') {
      ++c.p;
    }
    if (c.at_end() || *c.p != q) {
      return false;
    }
    a.value = std::string_view(v, static_cast<std::size_t>(c.p - v));
    ++c.p;
    if (n < attrs.size()) {
      attrs[n++] = a;
    }
  }
}

std::string_view trimmed(std::string_view t) noexcept {
  auto space = [](char ch) { return ch == ' ' || ch == '\t' || ch == '\r' || ch == '\n'; };
  while (!t.empty() && space(t.front())) {
    t.remove_prefix(1);
  }
  while (!t.empty() && space(t.back())) {
    t.remove_suffix(1);
  }
  return t;
}

bool to_double(std::string_view t, double& v) noexcept {
  t = trimmed(t);
  if (!t.empty() && t.front() == '+') {
    t.remove_prefix(1);
  }
  if (t.empty()) {
    return false;
  }
  const auto [p, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  return ec == std::errc() && p == t.data() + t.size() && std::isfinite(v);
}

bool to_int(std::string_view t, std::int64_t& v) noexcept {
  t = trimmed(t);
  if (t.empty()) {
    return false;
  }
  const auto [p, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  return ec == std::errc() && p == t.data() + t.size();
}

void name_error(ScanError& e, ScanResult r, std::size_t offset, std::string_view a,
                std::string_view b = {}) noexcept {
  e.result = r;
  e.offset = offset;
  std::size_t n = 0;
  auto put = [&](std::string_view s) {
    for (const char ch : s) {
      if (n + 1 < e.what.size()) {
        e.what[n++] = ch;
      }
    }
  };
  put(a);
  if (!b.empty()) {
    put(".");
    put(b);
  }
  e.what[n] = '\0';
}

// Skips the content of an element up to and including its end tag (nested elements allowed
// up to kMaxDepth). @p name: the element's own name.
bool skip_content(Cursor& c, std::string_view name, int depth) noexcept {
  if (depth > kMaxDepth) {
    return false;
  }
  while (true) {
    while (c.p < c.end && *c.p != '<') {
      ++c.p;
    }
    if (c.at_end()) {
      return false;
    }
    if (c.starts("</")) {
      c.p += 2;
      std::string_view end_name;
      if (!read_name(c, end_name) || end_name != name) {
        return false;
      }
      c.skip_ws();
      if (c.peek() != '>') {
        return false;
      }
      ++c.p;
      return true;
    }
    ++c.p;
    std::string_view child;
    if (!read_name(c, child)) {
      return false;
    }
    std::array<Attr, kMaxAttributes> attrs{};
    std::size_t n = 0;
    if (!read_attributes(c, attrs, n)) {
      return false;
    }
    if (c.starts("/>")) {
      c.p += 2;
      continue;
    }
    ++c.p;  // '>'
    if (!skip_content(c, child, depth + 1)) {
      return false;
    }
  }
}

const Attr* find_attr(const std::array<Attr, kMaxAttributes>& attrs, std::size_t n,
                      std::string_view name) noexcept {
  for (std::size_t i = 0; i < n; ++i) {
    if (attrs[i].name == name) {
      return &attrs[i];
    }
  }
  return nullptr;
}

// Reads the six attributes @p names[] of an element into @p out.
bool read_six(const std::array<Attr, kMaxAttributes>& attrs, std::size_t n,
              const std::array<std::string_view, 6>& names, std::array<double, 6>& out,
              std::string_view element, std::size_t offset, ScanError& e) noexcept {
  for (std::size_t i = 0; i < 6; ++i) {
    const Attr* a = find_attr(attrs, n, names[i]);
    if (a == nullptr || !to_double(a->value, out[i])) {
      name_error(e, ScanResult::kBadValue, offset, element, names[i]);
      return false;
    }
  }
  return true;
}

constexpr std::array<std::string_view, 6> kAxes = {"A1", "A2", "A3", "A4", "A5", "A6"};
constexpr std::array<std::string_view, 6> kPose = {"X", "Y", "Z", "A", "B", "C"};

}  // namespace

const char* to_string(ScanResult r) noexcept {
  switch (r) {
    case ScanResult::kOk:
      return "ok";
    case ScanResult::kOversize:
      return "oversize";
    case ScanResult::kMalformed:
      return "malformed";
    case ScanResult::kWrongRoot:
      return "not a <Rob> packet";
    case ScanResult::kMissingElement:
      return "element missing";
    case ScanResult::kBadValue:
      return "bad value";
  }
  return "?";
}

RobotPacketScanner::RobotPacketScanner(const EthernetConfig& config)
    : want_actual_axes_(config.sends("DEF_AIPos")),
      want_setpoint_axes_(config.sends("DEF_ASPos")),
      want_actual_pose_(config.sends("DEF_RIst")),
      want_setpoint_pose_(config.sends("DEF_RSol")),
      want_delay_(config.sends("DEF_Delay")) {}

ScanResult RobotPacketScanner::scan_rt(std::span<const char> datagram, RobotPacket& out,
                                       ScanError& error) const noexcept {
  error = ScanError{};
  out = RobotPacket{};
  if (datagram.size() > kMaxDatagramBytes) {
    name_error(error, ScanResult::kOversize, kMaxDatagramBytes, "datagram");
    return error.result;
  }
  Cursor c{datagram.data(), datagram.data(), datagram.data() + datagram.size()};
  auto malformed = [&](std::string_view where) {
    name_error(error, ScanResult::kMalformed, c.offset(), where);
    return error.result;
  };
  c.skip_ws();
  if (c.starts("<?")) {  // an XML declaration
    while (!c.at_end() && !c.starts("?>")) {
      ++c.p;
    }
    if (c.at_end()) {
      return malformed("declaration");
    }
    c.p += 2;
    c.skip_ws();
  }
  if (c.peek() != '<') {
    return malformed("root");
  }
  ++c.p;
  std::string_view root;
  std::array<Attr, kMaxAttributes> attrs{};
  std::size_t n = 0;
  if (!read_name(c, root)) {
    return malformed("root");
  }
  if (root != "Rob") {
    name_error(error, ScanResult::kWrongRoot, 1, root);
    return error.result;
  }
  if (!read_attributes(c, attrs, n)) {
    return malformed("Rob");
  }
  if (c.starts("/>")) {
    name_error(error, ScanResult::kMissingElement, c.offset(), "IPOC");
    return error.result;
  }
  ++c.p;  // '>'
  bool have_ipoc = false;
  bool closed = false;
  while (!closed) {
    while (c.p < c.end && *c.p != '<') {
      ++c.p;  // whitespace (or stray text) between elements
    }
    if (c.at_end()) {
      return malformed("Rob (no end tag)");
    }
    if (c.starts("<!--")) {
      while (!c.at_end() && !c.starts("-->")) {
        ++c.p;
      }
      if (c.at_end()) {
        return malformed("comment");
      }
      c.p += 3;
      continue;
    }
    if (c.starts("</")) {
      c.p += 2;
      std::string_view end_name;
      if (!read_name(c, end_name) || end_name != "Rob") {
        return malformed("Rob (end tag)");
      }
      c.skip_ws();
      if (c.peek() != '>') {
        return malformed("Rob (end tag)");
      }
      ++c.p;
      closed = true;
      break;
    }
    const std::size_t at = c.offset();
    ++c.p;
    std::string_view name;
    if (!read_name(c, name)) {
      return malformed("element");
    }
    if (!read_attributes(c, attrs, n)) {
      return malformed(name);
    }
    std::string_view text;
    if (c.starts("/>")) {
      c.p += 2;
    } else {
      ++c.p;  // '>'
      const char* t = c.p;
      while (c.p < c.end && *c.p != '<') {
        ++c.p;
      }
      text = std::string_view(t, static_cast<std::size_t>(c.p - t));
      if (c.starts("</")) {
        c.p += 2;
        std::string_view end_name;
        if (!read_name(c, end_name) || end_name != name) {
          return malformed(name);
        }
        c.skip_ws();
        if (c.peek() != '>') {
          return malformed(name);
        }
        ++c.p;
      } else if (!skip_content(c, name, 1)) {  // nested elements (not ones we read)
        return malformed(name);
      }
    }
    if (name == "IPOC") {
      if (!to_int(text, out.ipoc)) {
        name_error(error, ScanResult::kBadValue, at, "IPOC");
        return error.result;
      }
      have_ipoc = true;
    } else if (name == "AIPos" && want_actual_axes_) {
      if (!read_six(attrs, n, kAxes, out.actual_axes_deg, name, at, error)) {
        return error.result;
      }
      out.has_actual_axes = true;
    } else if (name == "ASPos" && want_setpoint_axes_) {
      if (!read_six(attrs, n, kAxes, out.setpoint_axes_deg, name, at, error)) {
        return error.result;
      }
      out.has_setpoint_axes = true;
    } else if (name == "RIst" && want_actual_pose_) {
      if (!read_six(attrs, n, kPose, out.actual_pose, name, at, error)) {
        return error.result;
      }
      out.has_actual_pose = true;
    } else if (name == "RSol" && want_setpoint_pose_) {
      if (!read_six(attrs, n, kPose, out.setpoint_pose, name, at, error)) {
        return error.result;
      }
      out.has_setpoint_pose = true;
    } else if (name == "Delay" && want_delay_) {
      const Attr* d = find_attr(attrs, n, "D");
      if (d == nullptr || !to_int(d->value, out.delay)) {
        name_error(error, ScanResult::kBadValue, at, "Delay", "D");
        return error.result;
      }
      out.has_delay = true;
    }
  }
  c.skip_ws();
  if (!c.at_end()) {
    return malformed("after </Rob>");
  }
  const std::size_t end = c.offset();
  if (!have_ipoc) {
    name_error(error, ScanResult::kMissingElement, end, "IPOC");
  } else if (want_actual_axes_ && !out.has_actual_axes) {
    name_error(error, ScanResult::kMissingElement, end, "AIPos");
  } else if (want_setpoint_axes_ && !out.has_setpoint_axes) {
    name_error(error, ScanResult::kMissingElement, end, "ASPos");
  } else if (want_actual_pose_ && !out.has_actual_pose) {
    name_error(error, ScanResult::kMissingElement, end, "RIst");
  } else if (want_setpoint_pose_ && !out.has_setpoint_pose) {
    name_error(error, ScanResult::kMissingElement, end, "RSol");
  } else if (want_delay_ && !out.has_delay) {
    name_error(error, ScanResult::kMissingElement, end, "Delay");
  }
  return error.result;
}

ReplyWriter::ReplyWriter(const EthernetConfig& config) : sentype_(config.sentype) {
  for (const ReceiveElement& r : config.receive) {
    auto g = std::find_if(groups_.begin(), groups_.end(),
                          [&](const Group& x) { return x.element == r.element; });
    if (g == groups_.end()) {
      groups_.push_back(Group{r.element, {}});
      g = groups_.end() - 1;
    }
    g->fields.push_back(Field{r.attribute, n_values_, r.type});
    tags_.push_back(r.tag);
    ++n_values_;
  }
  for (const Group& g : groups_) {
    const bool any_text = std::any_of(g.fields.begin(), g.fields.end(),
                                      [](const Field& f) { return f.attribute.empty(); });
    if (any_text && g.fields.size() > 1) {
      throw EthernetConfigError(config.file + ": RECEIVE: element '" + g.element +
                                "' is both a value and a set of attributes");
    }
  }
}

int ReplyWriter::slot_of(const std::string& tag) const {
  const auto it = std::find(tags_.begin(), tags_.end(), tag);
  return it == tags_.end() ? -1 : static_cast<int>(it - tags_.begin());
}

std::size_t ReplyWriter::write_rt(std::int64_t ipoc, std::span<const double> values,
                                  std::span<char> out) const noexcept {
  if (values.size() < n_values_) {
    return 0;
  }
  std::size_t n = 0;
  bool ok = true;
  auto put = [&](std::string_view s) {
    if (n + s.size() > out.size()) {
      ok = false;
      return;
    }
    std::memcpy(out.data() + n, s.data(), s.size());
    n += s.size();
  };
  auto put_value = [&](double v, ValueType type) {
    if (!std::isfinite(v)) {
      ok = false;
      return;
    }
    std::array<char, 40> buf{};
    std::to_chars_result r{};
    if (type == ValueType::kDouble) {
      r = std::to_chars(buf.data(), buf.data() + buf.size(), v, std::chars_format::fixed, 6);
    } else {
      r = std::to_chars(buf.data(), buf.data() + buf.size(),
                        static_cast<std::int64_t>(std::llround(v)));
    }
    if (r.ec != std::errc()) {
      ok = false;
      return;
    }
    put(std::string_view(buf.data(), static_cast<std::size_t>(r.ptr - buf.data())));
  };
  put("<Sen Type=\"");
  put(sentype_);
  put("\">");
  for (const Group& g : groups_) {
    const bool text = g.fields.size() == 1 && g.fields.front().attribute.empty();
    put("<");
    put(g.element);
    if (text) {
      put(">");
      put_value(values[g.fields.front().slot], g.fields.front().type);
      put("</");
      put(g.element);
      put(">");
      continue;
    }
    for (const Field& f : g.fields) {
      put(" ");
      put(f.attribute);
      put("=\"");
      put_value(values[f.slot], f.type);
      put("\"");
    }
    put("/>");
  }
  put("<IPOC>");
  std::array<char, 24> buf{};
  const auto r = std::to_chars(buf.data(), buf.data() + buf.size(), ipoc);
  put(std::string_view(buf.data(), static_cast<std::size_t>(r.ptr - buf.data())));
  put("</IPOC></Sen>");
  return ok ? n : 0;
}

}  // namespace linetrack::drivers::rsi
