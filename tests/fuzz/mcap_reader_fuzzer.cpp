// libFuzzer target: the MCAP reader and the recording decoder on arbitrary bytes. Any input
// must end in a result or a FormatError / ConfigError: a crash, a sanitizer report, another
// exception escaping, or a hang is a finding. Run by scripts/fuzz.sh.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "linetrack/drivers/mcap/mcap.hpp"
#include "linetrack/firmware/config_reader.hpp"
#include "linetrack/firmware/recording.hpp"
#include "linetrack/firmware/recording_reader.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using linetrack::drivers::mcap::FormatError;
  using linetrack::drivers::mcap::Reader;
  using linetrack::drivers::mcap::ReadMode;
  const std::vector<std::uint8_t> bytes(data, data + size);
  try {
    Reader r(bytes, "fuzz.mcap");
    std::size_t total = 0;
    (void)r.read([&](const linetrack::drivers::mcap::MessageView& m) { total += m.data.size(); },
                 ReadMode::kRecover);
  } catch (const FormatError&) {
  }
  try {
    Reader r(bytes, "fuzz.mcap");
    (void)linetrack::firmware::load_recording(r, "fuzz.mcap");
  } catch (const FormatError&) {
  } catch (const linetrack::firmware::ConfigError&) {
  }
  return 0;
}
