#include "linetrack/drivers/rsi/ethernet_config.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <fstream>
#include <pugixml.hpp>
#include <set>
#include <sstream>

namespace linetrack::drivers::rsi {
namespace {

// pugixml gives byte offsets; messages name lines.
int line_of(const std::string& text, std::ptrdiff_t offset) {
  if (offset < 0) {
    return 0;
  }
  const auto end = text.begin() + std::min<std::ptrdiff_t>(offset, std::ssize(text));
  return 1 + static_cast<int>(std::count(text.begin(), end, '\n'));
}

std::string upper(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::toupper(c)); });
  return s;
}

struct Ctx {
  const std::string& text;
  const std::string& name;
  [[noreturn]] void fail(const pugi::xml_node& n, const std::string& what) const {
    throw EthernetConfigError(name + ":" + std::to_string(line_of(text, n.offset_debug())) + ": " +
                              what);
  }
};

// Controllers' files and the published examples spell tags and attributes in upper case, some
// tools in mixed case: look both up.
pugi::xml_node child(const pugi::xml_node& n, const char* name) {
  for (pugi::xml_node c = n.first_child(); c; c = c.next_sibling()) {
    if (c.type() == pugi::node_element && upper(c.name()) == name) {
      return c;
    }
  }
  return {};
}

pugi::xml_attribute attribute(const pugi::xml_node& n, const char* name) {
  for (pugi::xml_attribute a = n.first_attribute(); a; a = a.next_attribute()) {
    if (upper(a.name()) == name) {
      return a;
    }
  }
  return {};
}

std::string text_of(const Ctx& ctx, const pugi::xml_node& config, const char* key) {
  const pugi::xml_node n = child(config, key);
  if (!n) {
    ctx.fail(config, std::string("CONFIG: missing <") + key + ">");
  }
  std::string t = n.text().get();
  t.erase(0, t.find_first_not_of(" \t\r\n"));
  t.erase(t.find_last_not_of(" \t\r\n") + 1);
  return t;
}

ValueType type_of(const Ctx& ctx, const pugi::xml_node& e, const std::string& tag) {
  const pugi::xml_attribute a = attribute(e, "TYPE");
  if (!a) {
    ctx.fail(e, "element '" + tag + "': missing TYPE");
  }
  const std::string t = upper(a.value());
  if (t == "DOUBLE") {
    return ValueType::kDouble;
  }
  if (t == "LONG") {
    return ValueType::kLong;
  }
  if (t == "BOOL") {
    return ValueType::kBool;
  }
  if (t == "STRING") {
    return ValueType::kString;
  }
  ctx.fail(e, "element '" + tag + "': TYPE '" + a.value() +
                  "' is not one of DOUBLE, LONG, BOOL, STRING");
}

pugi::xml_node elements_of(const Ctx& ctx, const pugi::xml_node& root, const char* section) {
  const pugi::xml_node s = child(root, section);
  if (!s) {
    ctx.fail(root, std::string("missing <") + section + ">");
  }
  const pugi::xml_node e = child(s, "ELEMENTS");
  if (!e) {
    ctx.fail(s, std::string(section) + ": missing <ELEMENTS>");
  }
  return e;
}

}  // namespace

const ReceiveElement* EthernetConfig::find_receive(const std::string& tag) const {
  const auto it =
      std::find_if(receive.begin(), receive.end(), [&](const auto& e) { return e.tag == tag; });
  return it == receive.end() ? nullptr : &*it;
}

bool EthernetConfig::sends(const std::string& tag) const {
  return std::any_of(send.begin(), send.end(), [&](const auto& e) { return e.tag == tag; });
}

EthernetConfig parse_ethernet_config(const std::string& text, const std::string& name) {
  const Ctx ctx{text, name};
  pugi::xml_document doc;
  const pugi::xml_parse_result parsed = doc.load_string(text.c_str());
  if (!parsed) {
    throw EthernetConfigError(name + ":" + std::to_string(line_of(text, parsed.offset)) +
                              ": malformed XML: " + parsed.description());
  }
  const pugi::xml_node root = child(doc, "ROOT");
  if (!root) {
    throw EthernetConfigError(name + ": no <ROOT> element: not an RSI ethernet configuration");
  }
  EthernetConfig c;
  c.file = name;
  const pugi::xml_node config = child(root, "CONFIG");
  if (!config) {
    ctx.fail(root, "missing <CONFIG>");
  }
  c.ip_number = text_of(ctx, config, "IP_NUMBER");
  {
    const std::string port = text_of(ctx, config, "PORT");
    unsigned value = 0;
    const auto [p, ec] = std::from_chars(port.data(), port.data() + port.size(), value);
    if (ec != std::errc() || p != port.data() + port.size() || value == 0 || value > 65535) {
      ctx.fail(child(config, "PORT"), "CONFIG: PORT '" + port + "' is not a port number");
    }
    c.port = static_cast<std::uint16_t>(value);
  }
  c.sentype = text_of(ctx, config, "SENTYPE");
  if (c.sentype.empty()) {
    ctx.fail(child(config, "SENTYPE"), "CONFIG: SENTYPE is empty");
  }
  if (child(config, "ONLYSEND")) {
    c.only_send = upper(text_of(ctx, config, "ONLYSEND")) == "TRUE";
  }

  std::set<std::string> seen;
  for (pugi::xml_node e = elements_of(ctx, root, "SEND").first_child(); e; e = e.next_sibling()) {
    if (e.type() != pugi::node_element) {
      continue;
    }
    SendElement s;
    s.line = line_of(text, e.offset_debug());
    s.tag = attribute(e, "TAG").value();
    if (s.tag.empty()) {
      ctx.fail(e, "SEND: an element without TAG");
    }
    if (!seen.insert("send " + s.tag).second) {
      ctx.fail(e, "SEND: tag '" + s.tag + "' twice");
    }
    s.type = type_of(ctx, e, s.tag);
    s.indx = attribute(e, "INDX").value();
    c.send.push_back(std::move(s));
  }
  for (pugi::xml_node e = elements_of(ctx, root, "RECEIVE").first_child(); e;
       e = e.next_sibling()) {
    if (e.type() != pugi::node_element) {
      continue;
    }
    ReceiveElement r;
    r.line = line_of(text, e.offset_debug());
    r.tag = attribute(e, "TAG").value();
    if (r.tag.empty()) {
      ctx.fail(e, "RECEIVE: an element without TAG");
    }
    if (!seen.insert("receive " + r.tag).second) {
      ctx.fail(e, "RECEIVE: tag '" + r.tag + "' twice");
    }
    const auto dot = r.tag.find('.');
    r.element = r.tag.substr(0, dot);
    r.attribute = dot == std::string::npos ? std::string() : r.tag.substr(dot + 1);
    if (r.element.empty() || (dot != std::string::npos && r.attribute.empty())) {
      ctx.fail(e, "RECEIVE: tag '" + r.tag + "' is not ELEMENT or ELEMENT.ATTRIBUTE");
    }
    r.type = type_of(ctx, e, r.tag);
    const pugi::xml_attribute indx = attribute(e, "INDX");
    const pugi::xml_attribute holdon = attribute(e, "HOLDON");
    if (!indx || !holdon) {
      ctx.fail(e, "RECEIVE: element '" + r.tag + "' needs INDX and HOLDON");
    }
    r.indx = indx.as_int();
    const std::string h = holdon.value();
    if (h != "0" && h != "1") {
      ctx.fail(e, "RECEIVE: element '" + r.tag + "': HOLDON '" + h + "' is not 0 or 1");
    }
    r.holdon = h == "1";
    c.receive.push_back(std::move(r));
  }
  return c;
}

EthernetConfig load_ethernet_config(const std::string& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    throw EthernetConfigError(file + ": cannot read the RSI ethernet configuration");
  }
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_ethernet_config(ss.str(), file);
}

}  // namespace linetrack::drivers::rsi
