#pragma once
/// @file
/// `linetrack doctor`: checks the host against a cell's configuration before it runs, and says
/// in words what is missing and which command or file fixes it: the PREEMPT_RT kernel, RT
/// throttling, the loop CPU's isolation, frequency governor and clock source, the real-time
/// limits and capabilities of the user it runs as, the configured devices, and a short probe of
/// the loop's own timer path. Each check is PASS, WARN or FAIL; a FAIL means the cell must not
/// run as configured.
///
/// The host is read through a root directory (default "/"), so that the checks can be tested
/// against a prepared tree; the limits and capabilities are the calling process's own.

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {

enum class CheckLevel : std::uint8_t { kPass, kWarn, kFail };

struct DoctorCheck {
  std::string name;  ///< e.g. "kernel.preempt_rt"
  CheckLevel level = CheckLevel::kPass;
  std::string detail;  ///< what was found
  std::string fix;     ///< what to do (empty on PASS)
};

/// The loop's timer path measured: clock_nanosleep to each slot of the period at loop.priority.
struct LatencyProbe {
  std::int64_t wakeups = 0;
  double p99_us = 0.0;
  double max_us = 0.0;
  bool sched_fifo = false;  ///< the probe thread got SCHED_FIFO at loop.priority
};

/// The interface that holds IPv4 @p address on this host (getifaddrs(3)); "" if none.
std::string interface_holding(const std::string& address);
/// @p nic's rx-usecs (SIOCETHTOOL, ETHTOOL_GCOALESCE); nothing if the driver does not say.
std::optional<std::uint32_t> nic_rx_coalesce_usecs(const std::string& nic);

struct DoctorOptions {
  std::string root = "/";  ///< where /sys, /proc and /dev are read
  std::chrono::nanoseconds probe{std::chrono::seconds(10)};  ///< 0: no latency probe
  /// The network interface that holds an IPv4 address ("" none); default: getifaddrs(3).
  std::function<std::string(const std::string& address)> interface_of = interface_holding;
  /// A NIC's rx-usecs interrupt coalescing (nothing: not readable); default: the ethtool ioctl.
  std::function<std::optional<std::uint32_t>(const std::string& nic)> rx_coalesce_usecs =
      nic_rx_coalesce_usecs;
};

/// The process's own real-time rights (measured by the caller; replaceable in tests).
struct ProcessRights {
  std::uint64_t rtprio_limit = 0;  ///< RLIMIT_RTPRIO (soft)
  bool memlock_unlimited = false;  ///< RLIMIT_MEMLOCK is RLIM_INFINITY
  std::uint64_t memlock_bytes = 0;
  bool cap_sys_nice = false;  ///< effective
  bool cap_ipc_lock = false;  ///< effective
  std::string user;
};

struct DoctorReport {
  std::vector<DoctorCheck> checks;
  std::optional<LatencyProbe> probe;
  [[nodiscard]] bool ok() const noexcept;  ///< no FAIL
};

/// This process's rights: getrlimit and /proc/self/status (CapEff).
ProcessRights current_rights();

/// Runs every check for @p config. Never throws for what it finds (a missing file is a finding).
DoctorReport run_doctor(const AppConfig& config, const DoctorOptions& options,
                        const ProcessRights& rights);

/// The probe alone: @p duration of wake-ups on the loop's period at its priority and CPU.
LatencyProbe probe_latency(const rt::ExecutiveConfig& executive, std::chrono::nanoseconds duration);

void print_doctor_text(std::ostream& os, const DoctorReport& report);
void print_doctor_json(std::ostream& os, const DoctorReport& report);
const char* level_name(CheckLevel level) noexcept;

}  // namespace linetrack::firmware
