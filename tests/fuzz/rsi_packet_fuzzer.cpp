// libFuzzer target: the RSI robot packet scanner (the RT path's parser of every datagram the
// robot controller, or anything else on the port, sends) on arbitrary bytes, built from the
// shipped ethernet configuration. Any input must end in a ScanResult: a crash, a sanitizer
// report, a hang, or an accepted packet with a non-finite value is a finding. Run by
// scripts/fuzz.sh.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <string>

#include "linetrack/drivers/rsi/ethernet_config.hpp"
#include "linetrack/drivers/rsi/packet.hpp"

namespace {
const linetrack::drivers::rsi::RobotPacketScanner& scanner() {
  static const linetrack::drivers::rsi::RobotPacketScanner s(
      linetrack::drivers::rsi::load_ethernet_config(std::string(LINETRACK_SOURCE_DIR) +
                                                    "/config/rsi/linetrack_axis_corrections.xml"));
  return s;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using linetrack::drivers::rsi::ScanResult;
  linetrack::drivers::rsi::RobotPacket p;
  linetrack::drivers::rsi::ScanError e;
  const std::span<const char> bytes(reinterpret_cast<const char*>(data), size);
  const ScanResult r = scanner().scan_rt(bytes, p, e);
  if (r == ScanResult::kOk) {
    for (std::size_t i = 0; i < 6; ++i) {
      if (!std::isfinite(p.actual_axes_deg[i]) || !std::isfinite(p.setpoint_axes_deg[i]) ||
          !std::isfinite(p.actual_pose[i])) {
        std::abort();  // an accepted packet carries only finite numbers
      }
    }
  } else if (e.name().empty() || e.offset > size + 1) {
    std::abort();  // a refusal always names what and where
  }
  return 0;
}
