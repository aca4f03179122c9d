#pragma once
/// @file
/// RSI datagrams, built from the ethernet configuration at start-up and used on the RT path.
///
/// @par Robot -> us (`<Rob Type="KUKA">`)
/// RobotPacketScanner reads the elements the configuration's `<SEND>` lists (`DEF_AIPos` ->
/// `<AIPos A1..A6/>`, `DEF_ASPos`, `DEF_RIst` -> `<RIst X Y Z A B C/>`, `DEF_RSol`,
/// `DEF_Delay` -> `<Delay D/>`) and always `<IPOC>`. Element and attribute names are matched
/// as the published formats spell them, attribute names of the root also in upper case
/// (`Type`/`TYPE`); elements the file does not list are skipped, an element it lists but the
/// packet lacks is an error naming it. No allocation, no exception, bounded by the datagram.
///
/// @par Us -> robot (`<Sen Type="SENTYPE">`)
/// ReplyWriter writes the `<RECEIVE>` elements in the file's order, grouped by element
/// (`AK.A1..A6` -> `<AK A1=".." .. A6=".."/>`, `Stop` -> `<Stop>0</Stop>`), and the echoed
/// `<IPOC>`, into a caller's buffer. No allocation; a value that is not finite is never
/// written (the write fails).

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "linetrack/drivers/rsi/ethernet_config.hpp"

namespace linetrack::drivers::rsi {

/// Larger datagrams are refused unread (the controller's packets are a few hundred bytes).
inline constexpr std::size_t kMaxDatagramBytes = 4096;

struct RobotPacket {
  std::int64_t ipoc = 0;
  bool has_actual_axes = false;    ///< AIPos
  bool has_setpoint_axes = false;  ///< ASPos
  bool has_actual_pose = false;    ///< RIst
  bool has_setpoint_pose = false;  ///< RSol
  bool has_delay = false;          ///< Delay
  std::array<double, 6> actual_axes_deg{};
  std::array<double, 6> setpoint_axes_deg{};
  std::array<double, 6> actual_pose{};  ///< X Y Z (mm) A B C (deg)
  std::array<double, 6> setpoint_pose{};
  std::int64_t delay = 0;  ///< the robot's count of late replies
};

enum class ScanResult : std::uint8_t {
  kOk,
  kOversize,        ///< longer than kMaxDatagramBytes
  kMalformed,       ///< not well-formed (unterminated tag, attribute, mismatched end tag)
  kWrongRoot,       ///< the root is not <Rob>
  kMissingElement,  ///< an element the configuration lists (or IPOC) is absent
  kBadValue,        ///< an attribute or text that is not a number, or a missing attribute
};

/// What a failed scan names: the element (and attribute) and the byte offset. Fixed storage.
struct ScanError {
  ScanResult result = ScanResult::kOk;
  std::size_t offset = 0;
  std::array<char, 48> what{};  ///< NUL-terminated, e.g. "AIPos.A3"
  [[nodiscard]] std::string_view name() const noexcept { return what.data(); }
};

[[nodiscard]] const char* to_string(ScanResult r) noexcept;

class RobotPacketScanner {
 public:
  /// Setup time: the elements @p config's SEND lists become required.
  explicit RobotPacketScanner(const EthernetConfig& config);
  /// Reads @p datagram into @p out (fields not sent keep has_* false). RT-safe.
  ScanResult scan_rt(std::span<const char> datagram, RobotPacket& out,
                     ScanError& error) const noexcept;

 private:
  bool want_actual_axes_ = false;
  bool want_setpoint_axes_ = false;
  bool want_actual_pose_ = false;
  bool want_setpoint_pose_ = false;
  bool want_delay_ = false;
};

class ReplyWriter {
 public:
  /// Setup time: the layout of the reply from @p config's RECEIVE elements.
  explicit ReplyWriter(const EthernetConfig& config);
  /// The number of values a reply carries (one per RECEIVE element, in the file's order).
  [[nodiscard]] std::size_t values() const noexcept { return n_values_; }
  /// The value slot of receive tag @p tag (`AK.A1`), or -1. Setup time.
  [[nodiscard]] int slot_of(const std::string& tag) const;
  /// Writes the reply echoing @p ipoc with @p values (values() of them) into @p out. Returns
  /// the bytes written, or 0 when @p out is too small, a value is missing or not finite
  /// (nothing is sent then). RT-safe.
  std::size_t write_rt(std::int64_t ipoc, std::span<const double> values,
                       std::span<char> out) const noexcept;

 private:
  struct Field {
    std::string attribute;  ///< empty: the element's text
    std::size_t slot = 0;
    ValueType type = ValueType::kDouble;
  };
  struct Group {
    std::string element;
    std::vector<Field> fields;
  };
  std::string sentype_;
  std::vector<Group> groups_;
  std::vector<std::string> tags_;  // slot -> tag
  std::size_t n_values_ = 0;
};

}  // namespace linetrack::drivers::rsi
