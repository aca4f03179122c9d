// The commands that are not a run of the loop: schema, calibration show|reset, doctor,
// trigger-test, replay, record-fix. Each returns the process's exit code.
#include "tool_commands.hpp"

#include <algorithm>
#include <filesystem>
#include <iomanip>
#include <iostream>

#include "linetrack/drivers/mcap/mcap.hpp"
#include "linetrack/drivers/trigger/gpiod_trigger.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/doctor.hpp"
#include "linetrack/firmware/recording_reader.hpp"
#include "linetrack/firmware/replay.hpp"
#include "linetrack/firmware/trigger_test.hpp"
#include "state_commands.hpp"

namespace linetrack::firmware {

int schema_command(const std::string& config_file) {
  try {
    const std::vector<ConfigKey> keys = config_schema(config_file);
    std::size_t w = 0;
    for (const ConfigKey& k : keys) {
      w = std::max(w, k.key.size());
    }
    for (const ConfigKey& k : keys) {
      std::cout << std::left << std::setw(static_cast<int>(w) + 2) << k.key << std::setw(14)
                << k.type << std::setw(22) << k.default_text() << k.range_text() << "\n";
    }
    return 0;
  } catch (const ConfigError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  }
}

int calibration_state_command(const std::string& state_action, const std::string& config_file,
                              const std::vector<std::string>& overrides, bool json) {
  try {
    return calibration_command(state_action, load_app_config(config_file, overrides), json,
                               std::cout);
  } catch (const ConfigError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  } catch (const std::exception& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  }
}

int doctor_command(const std::string& config_file, const std::vector<std::string>& overrides,
                   double probe_s, bool json) {
  try {
    const AppConfig c = config_file.empty() ? AppConfig{} : load_app_config(config_file, overrides);
    DoctorOptions o;
    o.probe = std::chrono::nanoseconds(static_cast<std::int64_t>(probe_s * 1e9));
    const DoctorReport r = run_doctor(c, o, current_rights());
    if (json) {
      print_doctor_json(std::cout, r);
    } else {
      print_doctor_text(std::cout, r);
    }
    return r.ok() ? 0 : 1;
  } catch (const ConfigError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  }
}

int trigger_test_command(const std::string& config_file, const std::vector<std::string>& overrides,
                         std::size_t trigger_count, bool json) {
  try {
    const AppConfig c = load_app_config(config_file, overrides);
    const TriggerTestReport r = run_trigger_test(c, trigger_count);
    if (json) {
      print_trigger_test_json(std::cout, r);
    } else {
      print_trigger_test_text(std::cout, r);
    }
    return 0;
  } catch (const ConfigError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  } catch (const linetrack::drivers::TriggerError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  } catch (const std::exception& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  }
}

int replay_command(const std::string& replay_file, const std::vector<std::string>& overrides,
                   bool check, bool json) {
  try {
    ReplayOptions ro;
    ro.overrides = overrides;
    ro.check = check;
    const ReplaySummary s = replay(replay_file, ro);
    if (json) {
      print_replay_json(std::cout, s);
    } else {
      print_replay_text(std::cout, s);
    }
    // --check: 1 a checked cycle differs; 3 none differs but the recording's inputs end
    // early (recorder drops), so the rest could not be checked.
    if (s.first_difference) {
      return 1;
    }
    return s.checked && s.unchecked_cycles > 0 ? kExitCheckIncomplete : 0;
  } catch (const linetrack::drivers::mcap::FormatError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  } catch (const ConfigError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  } catch (const std::exception& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  }
}

int record_fix_command(const std::string& fix_file, std::string fix_out) {
  try {
    if (fix_out.empty()) {
      std::filesystem::path p(fix_file);
      fix_out = (p.parent_path() / (p.stem().string() + ".fixed.mcap")).string();
    }
    if (std::filesystem::exists(fix_out) && std::filesystem::equivalent(fix_out, fix_file)) {
      std::cerr << "linetrack: error: --out must not be the damaged file itself\n";
      return kExitConfig;
    }
    const auto report = fix_recording(fix_file, fix_out);
    if (report.complete) {
      std::cout << fix_file << " was complete (" << report.chunks << " chunks, " << report.messages
                << " messages); rewrote it to " << fix_out << "\n";
    } else {
      std::cout << fix_file << ": " << report.problem << "\nrecovered " << report.chunks
                << " chunks, " << report.messages << " messages (intact up to offset "
                << report.good_end << ") into " << fix_out << "\n";
    }
    return 0;
  } catch (const linetrack::drivers::mcap::FormatError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  } catch (const std::exception& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace linetrack::firmware
