#pragma once
/// @file
/// The RSI ethernet configuration file: the same XML file the KUKA controller loads for its
/// ETHERNET object (`<ROOT><CONFIG>` with IP_NUMBER, PORT, SENTYPE, ONLYSEND; `<SEND><ELEMENTS>`:
/// what the robot sends; `<RECEIVE><ELEMENTS>`: what it accepts from us). The driver reads it at
/// start-up (pugixml) and builds its packet scanner and reply writer from it, so the two sides
/// cannot disagree about a tag. Setup time only: errors are exceptions naming file, line and tag.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace linetrack::drivers::rsi {

/// A configuration file that cannot be used: the message names the file, the line and the tag.
class EthernetConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class ValueType : std::uint8_t { kDouble, kLong, kBool, kString };

/// One element of `<SEND>` (robot -> us): an internal tag (`DEF_AIPos`, `DEF_Delay`, ...) or a
/// user tag (`Digout.o1`).
struct SendElement {
  std::string tag;
  ValueType type = ValueType::kDouble;
  std::string indx;  ///< "INTERNAL" for DEF_ tags, else the signal index
  int line = 0;      ///< in the file, for messages
};

/// One element of `<RECEIVE>` (us -> robot): `AK.A1` is attribute A1 of element `AK`; a tag
/// without a dot (`Stop`) is an element with the value as its text.
struct ReceiveElement {
  std::string tag;
  std::string element;    ///< `AK`
  std::string attribute;  ///< `A1`; empty: the value is the element's text
  ValueType type = ValueType::kDouble;
  int indx = 0;
  bool holdon = false;  ///< the controller keeps the last value when a reply is late
  int line = 0;
};

struct EthernetConfig {
  std::string file;
  std::string ip_number;  ///< the sensor's (our) address as the controller knows it
  std::uint16_t port = 0;
  std::string sentype;  ///< `<Sen Type="...">` must carry exactly this
  bool only_send = false;
  std::vector<SendElement> send;
  std::vector<ReceiveElement> receive;

  /// The receive element of @p tag (`AK.A1`), or nullptr.
  [[nodiscard]] const ReceiveElement* find_receive(const std::string& tag) const;
  /// Whether the robot sends @p tag (`DEF_AIPos`).
  [[nodiscard]] bool sends(const std::string& tag) const;
};

/// Reads @p file. Throws EthernetConfigError (unreadable file, malformed XML with its line, a
/// missing CONFIG key, an element without TAG, an unknown TYPE, a duplicated tag, a receive
/// element without INDX or HOLDON).
EthernetConfig load_ethernet_config(const std::string& file);
/// The same from text (tests); @p name stands for the file in messages.
EthernetConfig parse_ethernet_config(const std::string& text, const std::string& name);

}  // namespace linetrack::drivers::rsi
