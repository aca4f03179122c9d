#pragma once
// Shared by doctor.cpp (the host: kernel, CPU, limits, latency) and doctor_devices.cpp (the
// configured devices): how a check is added and how the host's files are read.

#include <optional>
#include <string>
#include <vector>

#include "linetrack/firmware/doctor.hpp"

namespace linetrack::firmware::detail {

/// The first line of a file under the root, trimmed; empty when it cannot be read.
std::optional<std::string> read_line(const std::string& root, const std::string& path);
/// "a, b, c".
std::string join(const std::vector<std::string>& items);
/// Whether @p cpu is in a kernel CPU list ("2-3,6").
bool in_cpu_list(const std::string& list, int cpu);
/// Bit @p cpu of a hex CPU mask ("ff", "00000000,0000000f").
bool in_cpu_mask(std::string mask, int cpu);
bool is_char_device(const std::string& path);
void add(DoctorReport& r, std::string name, CheckLevel level, std::string detail,
         std::string fix = {});

/// The configured devices: the robot interface (CAN bus, RSI NIC), the camera, the trigger.
void check_devices(DoctorReport& r, const AppConfig& c, const std::string& root,
                   const DoctorOptions& o);

}  // namespace linetrack::firmware::detail
