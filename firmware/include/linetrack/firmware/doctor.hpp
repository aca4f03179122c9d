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
/// The interface the kernel routes packets to IPv4 @p address through: a UDP socket connected to
/// it (no packet is sent) and the interface holding the source address it got; "" if none.
std::string route_interface(const std::string& address);

/// A network link as netlink reports it (RTM_GETLINK through libnl-route).
struct CanLink {
  std::string kind;                      ///< the link's type: "can", "vcan", "" (none)
  std::optional<std::uint32_t> bitrate;  ///< a CAN controller's configured bit rate
};
/// @p name's link (libnl-route-3); nothing if there is no such link.
std::optional<CanLink> can_link(const std::string& name);

/// What opening a device as the loop would gave: it worked (and what was negotiated), or why not.
struct DeviceAnswer {
  bool ok = false;
  std::string text;
};
/// The V4L2 camera of @p config opened and configured as the loop does (format, size, timings,
/// controls, buffers mapped; no streaming), then closed.
DeviceAnswer open_v4l2_as_loop(const AppConfig& config);
/// The GPIO trigger of @p config opened as the loop does (the output line requested low, its
/// idle level; the strobe line for rising edges), then released.
DeviceAnswer open_gpio_as_loop(const AppConfig& config);
/// The GigE camera at @p address asked for its identity from @p interface's address (unicast
/// GVCP, no discovery).
DeviceAnswer ask_gige_camera(const std::string& address, const std::string& interface);

struct DoctorOptions {
  std::string root = "/";  ///< where /sys, /proc and /dev are read
  std::chrono::nanoseconds probe{std::chrono::seconds(10)};  ///< 0: no latency probe
  /// The network interface that holds an IPv4 address ("" none); default: getifaddrs(3).
  std::function<std::string(const std::string& address)> interface_of = interface_holding;
  /// A NIC's rx-usecs interrupt coalescing (nothing: not readable); default: the ethtool ioctl.
  std::function<std::optional<std::uint32_t>(const std::string& nic)> rx_coalesce_usecs =
      nic_rx_coalesce_usecs;
  /// The interface packets to an address leave through; default: route_interface.
  std::function<std::string(const std::string& address)> route_of = route_interface;
  /// A CAN interface's link; default: netlink.
  std::function<std::optional<CanLink>(const std::string& name)> can_link_of = can_link;
  /// The devices opened as the loop would (only where the device node exists under root).
  std::function<DeviceAnswer(const AppConfig&)> open_v4l2 = open_v4l2_as_loop;
  std::function<DeviceAnswer(const AppConfig&)> open_gpio = open_gpio_as_loop;
  std::function<DeviceAnswer(const std::string& address, const std::string& interface)> ask_gige =
      ask_gige_camera;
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
