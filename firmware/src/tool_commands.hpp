#pragma once
// The commands that are not a run of the loop (tool_commands.cpp); each returns the exit code.

#include <cstddef>
#include <string>
#include <vector>

namespace linetrack::firmware {

inline constexpr int kExitConfig = 2;
inline constexpr int kExitNoRealtime = 3;
inline constexpr int kExitCheckIncomplete = 4;  // replay --check: identical as far as the inputs go

int schema_command(const std::string& config_file);
int calibration_state_command(const std::string& state_action, const std::string& config_file,
                              const std::vector<std::string>& overrides, bool json);
int doctor_command(const std::string& config_file, const std::vector<std::string>& overrides,
                   double probe_s, bool json);
int trigger_test_command(const std::string& config_file, const std::vector<std::string>& overrides,
                         std::size_t trigger_count, bool json);
int replay_command(const std::string& replay_file, const std::vector<std::string>& overrides,
                   bool check, bool json);
int record_fix_command(const std::string& fix_file, std::string fix_out);

}  // namespace linetrack::firmware
