#include "linetrack/firmware/doctor.hpp"

#include <arpa/inet.h>
#include <ifaddrs.h>
#include <linux/ethtool.h>
#include <linux/sockios.h>
#include <net/if.h>
#include <netinet/in.h>
#include <pthread.h>
#include <sys/ioctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "linetrack/drivers/clock.hpp"
#include "linetrack/rt/executive.hpp"
#include "linetrack/rt/timing.hpp"

namespace linetrack::firmware {
namespace {

/// The first line of a file under the root, trimmed; empty when it cannot be read.
std::optional<std::string> read_line(const std::string& root, const std::string& path) {
  std::ifstream in(root + path);
  std::string line;
  if (!in || !std::getline(in, line)) {
    return std::nullopt;
  }
  while (!line.empty() && (line.back() == '\n' || line.back() == ' ' || line.back() == '\r')) {
    line.pop_back();
  }
  return line;
}

/// "a, b, c".
std::string join(const std::vector<std::string>& items) {
  std::string list;
  for (const std::string& x : items) {
    list += (list.empty() ? "" : ", ") + x;
  }
  return list;
}

/// Whether @p cpu is in a kernel CPU list ("2-3,6").
bool in_cpu_list(const std::string& list, int cpu) {
  std::stringstream ss(list);
  for (std::string item; std::getline(ss, item, ',');) {
    if (item.empty()) {
      continue;
    }
    const auto dash = item.find('-');
    try {
      const int a = std::stoi(item.substr(0, dash));
      const int b = dash == std::string::npos ? a : std::stoi(item.substr(dash + 1));
      if (cpu >= a && cpu <= b) {
        return true;
      }
    } catch (const std::exception&) {
      return false;
    }
  }
  return false;
}

/// Bit @p cpu of a hex CPU mask ("ff", "00000000,0000000f").
bool in_cpu_mask(std::string mask, int cpu) {
  mask.erase(std::remove(mask.begin(), mask.end(), ','), mask.end());
  const auto digit = static_cast<std::size_t>(cpu / 4);
  if (digit >= mask.size()) {
    return false;
  }
  const char c = mask[mask.size() - 1 - digit];
  const int v =
      std::isdigit(static_cast<unsigned char>(c)) != 0 ? c - '0' : std::tolower(c) - 'a' + 10;
  return ((v >> (cpu % 4)) & 1) != 0;
}

bool is_char_device(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISCHR(st.st_mode);
}

void add(DoctorReport& r, std::string name, CheckLevel level, std::string detail,
         std::string fix = {}) {
  r.checks.push_back(DoctorCheck{std::move(name), level, std::move(detail),
                                 level == CheckLevel::kPass ? std::string() : std::move(fix)});
}

void check_kernel(DoctorReport& r, const std::string& root) {
  const auto release = read_line(root, "proc/sys/kernel/osrelease").value_or("unknown");
  const auto rt = read_line(root, "sys/kernel/realtime");
  if (rt && *rt == "1") {
    add(r, "kernel.preempt_rt", CheckLevel::kPass, "PREEMPT_RT kernel " + release);
  } else {
    add(r, "kernel.preempt_rt", CheckLevel::kFail,
        "kernel " + release + " is not PREEMPT_RT (/sys/kernel/realtime " +
            (rt ? "reads " + *rt : std::string("is missing")) + ")",
        "apt install linux-image-rt-amd64, reboot into it (GRUB makes the newest the default), "
        "then cat /sys/kernel/realtime must read 1");
  }
  const auto runtime = read_line(root, "proc/sys/kernel/sched_rt_runtime_us");
  if (!runtime) {
    add(r, "kernel.rt_throttling", CheckLevel::kWarn,
        "/proc/sys/kernel/sched_rt_runtime_us not readable: not measured",
        "check the kernel's RT throttling by hand");
  } else if (*runtime == "-1") {
    add(r, "kernel.rt_throttling", CheckLevel::kPass, "off (sched_rt_runtime_us = -1)");
  } else {
    const auto period = read_line(root, "proc/sys/kernel/sched_rt_period_us").value_or("?");
    add(r, "kernel.rt_throttling", CheckLevel::kWarn,
        "RT threads may run " + *runtime + " us of every " + period +
            " us, then the kernel stalls them (a busy loop gets descheduled)",
        "sysctl -w kernel.sched_rt_runtime_us=-1, and persist it: "
        "'kernel.sched_rt_runtime_us = -1' in /etc/sysctl.d/60-linetrack.conf");
  }
  const auto source =
      read_line(root, "sys/devices/system/clocksource/clocksource0/current_clocksource");
  if (!source) {
    add(r, "kernel.clocksource", CheckLevel::kWarn, "current clock source not readable",
        "cat /sys/devices/system/clocksource/clocksource0/current_clocksource");
  } else if (*source == "tsc") {
    add(r, "kernel.clocksource", CheckLevel::kPass, "tsc");
  } else {
    add(r, "kernel.clocksource", CheckLevel::kWarn,
        *source + " (slower and coarser to read than the TSC on x86)",
        "dmesg | grep -i tsc: if the TSC was marked unstable fix the BIOS/firmware; if it is "
        "reliable, add clocksource=tsc tsc=reliable to the kernel command line");
  }
}

void check_cpu(DoctorReport& r, const std::string& root, int cpu) {
  const int c = std::max(cpu, 0);
  const std::string base = "sys/devices/system/cpu/cpu" + std::to_string(c);
  if (cpu < 0) {
    add(r, "loop.cpu", CheckLevel::kWarn,
        "loop.cpu is not set: the loop thread may share its CPU with anything",
        "pick a CPU, isolate it (kernel command line isolcpus=N nohz_full=N rcu_nocbs=N "
        "irqaffinity="
        "<the others>) and set loop.cpu: N");
  } else if (!read_line(root, base + "/online").has_value() &&
             !read_line(root, base + "/topology/core_id").has_value()) {
    add(r, "loop.cpu", CheckLevel::kFail, "CPU " + std::to_string(cpu) + " does not exist",
        "set loop.cpu to one of /sys/devices/system/cpu/online");
  } else {
    const std::string isolated = read_line(root, "sys/devices/system/cpu/isolated").value_or("");
    const std::string nohz = read_line(root, "sys/devices/system/cpu/nohz_full").value_or("");
    const std::string irq = read_line(root, "proc/irq/default_smp_affinity").value_or("");
    const bool iso = in_cpu_list(isolated, cpu);
    const bool tickless = in_cpu_list(nohz, cpu);
    const bool irqs = !irq.empty() && in_cpu_mask(irq, cpu);
    std::string detail = "CPU " + std::to_string(cpu) + (iso ? " isolated" : " not isolated") +
                         (tickless ? ", nohz_full" : ", not nohz_full") +
                         (irqs ? ", in the default IRQ affinity" : "");
    if (iso && !irqs) {
      add(r, "loop.cpu", CheckLevel::kPass, detail);
    } else {
      add(r, "loop.cpu", CheckLevel::kWarn, detail,
          "kernel command line: isolcpus=" + std::to_string(cpu) +
              " nohz_full=" + std::to_string(cpu) + " rcu_nocbs=" + std::to_string(cpu) +
              " irqaffinity=<the other CPUs>; move the NIC's and CAN's IRQs off it "
              "(/proc/irq/*/smp_affinity_list)");
    }
  }
  const auto governor = read_line(root, base + "/cpufreq/scaling_governor");
  if (!governor) {
    add(r, "cpu.governor", CheckLevel::kWarn,
        "CPU " + std::to_string(c) + " has no cpufreq (a VM, or a fixed clock): not measured",
        "check the BIOS: fixed maximum frequency, no power-saving P-states");
  } else if (*governor == "performance") {
    add(r, "cpu.governor", CheckLevel::kPass, "performance");
  } else {
    add(r, "cpu.governor", CheckLevel::kWarn,
        "CPU " + std::to_string(c) + " governor '" + *governor +
            "': the clock ramps up only after the load comes",
        "cpupower frequency-set -g performance (package linux-cpupower), persisted by a unit");
  }
  std::vector<std::string> deep;
  int states = 0;
  for (int k = 0; k < 16; ++k) {
    const std::string s = base + "/cpuidle/state" + std::to_string(k);
    const auto latency = read_line(root, s + "/latency");
    if (!latency) {
      break;
    }
    ++states;
    const bool disabled = read_line(root, s + "/disable").value_or("0") == "1";
    if (!disabled && std::atoi(latency->c_str()) > 10) {
      deep.push_back(read_line(root, s + "/name").value_or("state" + std::to_string(k)) + " (" +
                     *latency + " us)");
    }
  }
  if (states == 0) {
    add(r, "cpu.cstates", CheckLevel::kPass,
        "CPU " + std::to_string(c) + " lists no cpuidle states (none to disable)");
  } else if (deep.empty()) {
    add(r, "cpu.cstates", CheckLevel::kPass,
        "no idle state with more than 10 us exit latency enabled (of " + std::to_string(states) +
            ")");
  } else {
    const std::string list = join(deep);
    add(r, "cpu.cstates", CheckLevel::kWarn,
        "CPU " + std::to_string(c) + " may sleep in " + list + ": a wake-up pays that latency",
        "kernel command line processor.max_cstate=1 intel_idle.max_cstate=0, or write 1 to "
        "/sys/devices/system/cpu/cpu" +
            std::to_string(c) + "/cpuidle/stateN/disable at boot");
  }
}

void check_rights(DoctorReport& r, const AppConfig& c, const ProcessRights& p) {
  const int prio = c.executive.priority;
  const std::string who = p.user.empty() ? "this user" : "user '" + p.user + "'";
  if (prio <= 0) {
    add(r, "limits.rtprio", CheckLevel::kPass, "loop.priority 0: no real-time scheduling asked");
  } else if (p.cap_sys_nice || p.rtprio_limit >= static_cast<std::uint64_t>(prio)) {
    add(r, "limits.rtprio", CheckLevel::kPass,
        p.cap_sys_nice ? "CAP_SYS_NICE"
                       : "RLIMIT_RTPRIO " + std::to_string(p.rtprio_limit) + " >= loop.priority " +
                             std::to_string(prio));
  } else {
    add(r, "limits.rtprio", CheckLevel::kFail,
        who + " may not use SCHED_FIFO " + std::to_string(prio) + " (RLIMIT_RTPRIO " +
            std::to_string(p.rtprio_limit) +
            ", no CAP_SYS_NICE): 'SCHED_FIFO: Operation not "
            "permitted'",
        "as the service: LimitRTPRIO=" + std::to_string(prio) +
            " or AmbientCapabilities=CAP_SYS_NICE in the unit; by hand: '@linetrack - rtprio " +
            std::to_string(prio) +
            "' in /etc/security/limits.d/linetrack.conf, add the user to group linetrack, log in "
            "again (limits.conf applies to new logins only)");
  }
  if (!c.executive.lock_memory) {
    add(r, "limits.memlock", CheckLevel::kPass, "memory locking not asked");
  } else if (p.cap_ipc_lock || p.memlock_unlimited) {
    add(r, "limits.memlock", CheckLevel::kPass,
        p.cap_ipc_lock ? "CAP_IPC_LOCK" : "RLIMIT_MEMLOCK unlimited");
  } else {
    add(r, "limits.memlock", CheckLevel::kFail,
        who + " may lock " + std::to_string(p.memlock_bytes / 1024) +
            " KiB (RLIMIT_MEMLOCK, no CAP_IPC_LOCK): mlockall of the loop fails and a page "
            "fault can stall it",
        "as the service: LimitMEMLOCK=infinity or AmbientCapabilities=CAP_IPC_LOCK; by hand: "
        "'@linetrack - memlock unlimited' in /etc/security/limits.d/linetrack.conf, log in "
        "again");
  }
}

/// The NIC to the robot controller: it holds the address RSI listens on, its link is up, its
/// IRQs stay off the loop's CPU and it does not hold packets back (interrupt coalescing).
void check_rsi_nic(DoctorReport& r, const AppConfig& c, const std::string& root,
                   const DoctorOptions& o) {
  const drivers::rsi::RsiRobotConfig& rsi = c.rsi.robot;
  const std::string address =
      rsi.listen_address.empty() ? rsi.ethernet.ip_number : rsi.listen_address;
  const std::string nic = o.interface_of ? o.interface_of(address) : std::string();
  if (nic.empty()) {
    add(r, "device.rsi", CheckLevel::kFail,
        "no interface holds " + address + " (the address the controller sends to, " +
            c.rsi.config_file + " IP_NUMBER or robot.rsi.listen_address)",
        "ip addr add " + address + "/24 dev <nic to the controller> (the RSI network, apart " +
            "from the KLI one), persisted in /etc/network/interfaces.d/");
    return;
  }
  if (nic == "lo") {
    add(r, "device.rsi", CheckLevel::kPass,
        address + " on loopback (the controller simulator on this machine)");
    return;
  }
  const std::string oper = read_line(root, "sys/class/net/" + nic + "/operstate").value_or("?");
  if (oper != "up") {
    add(r, "device.rsi", CheckLevel::kFail, address + " is on " + nic + ", whose link is " + oper,
        "the cable to the controller; ip link set " + nic + " up");
  } else {
    add(r, "device.rsi", CheckLevel::kPass, address + " on " + nic + ", link up");
  }
  // The NIC's IRQs (lines of /proc/interrupts that name it) and where they may run.
  std::ifstream irqs(root + "/proc/interrupts");
  std::string line;
  std::vector<std::string> on_loop;
  std::vector<std::string> all;
  while (std::getline(irqs, line)) {
    if (line.find(nic) == std::string::npos) {
      continue;
    }
    const std::size_t colon = line.find(':');
    const std::string irq = line.substr(0, colon);
    const std::string n = irq.substr(irq.find_first_not_of(' '));
    all.push_back(n);
    const std::string aff = read_line(root, "proc/irq/" + n + "/smp_affinity_list").value_or("");
    if (c.executive.cpu >= 0 && in_cpu_list(aff, c.executive.cpu)) {
      on_loop.push_back(n + " (" + aff + ")");
    }
  }
  if (all.empty()) {
    add(r, "device.rsi_irq", CheckLevel::kWarn, "no IRQ of " + nic + " in /proc/interrupts",
        "grep " + nic + " /proc/interrupts; pin its IRQ off loop.cpu");
  } else if (!on_loop.empty()) {
    const std::string list = join(on_loop);
    add(r, "device.rsi_irq", CheckLevel::kWarn,
        "IRQ " + list + " of " + nic + " may run on loop.cpu " + std::to_string(c.executive.cpu) +
            ": its IRQ thread (FIFO 50) below the loop waits for the loop, the robot's packet "
            "with it",
        "echo <another CPU> > /proc/irq/N/smp_affinity_list at boot, or keep it there with its "
        "thread above loop.priority: chrt -f -p " +
            std::to_string(std::min(99, c.executive.priority + 1)) + " $(pgrep irq/N-)");
  } else {
    const std::string list = join(all);
    add(r, "device.rsi_irq", CheckLevel::kPass,
        "IRQ " + list + " of " + nic +
            (c.executive.cpu >= 0 ? " off loop.cpu " + std::to_string(c.executive.cpu)
                                  : std::string(" (no loop.cpu set)")));
  }
  const std::optional<std::uint32_t> usecs =
      o.rx_coalesce_usecs ? o.rx_coalesce_usecs(nic) : std::nullopt;
  if (!usecs) {
    add(r, "device.rsi_coalescing", CheckLevel::kWarn,
        "the interrupt coalescing of " + nic + " is not readable", "ethtool -c " + nic);
  } else if (*usecs > 0) {
    add(r, "device.rsi_coalescing", CheckLevel::kWarn,
        nic + " holds received packets up to " + std::to_string(*usecs) +
            " us before its interrupt (rx-usecs): that much of the reply budget is gone",
        "ethtool -C " + nic + " rx-usecs 0 (persist it: a udev rule or a post-up line)");
  } else {
    add(r, "device.rsi_coalescing", CheckLevel::kPass, nic + " rx-usecs 0");
  }
}

void check_devices(DoctorReport& r, const AppConfig& c, const std::string& root,
                   const DoctorOptions& o) {
  if (c.robot_interface == RobotInterfaceKind::kCanopen) {
    const std::string dev = c.canopen.interface;
    const auto flags = read_line(root, "sys/class/net/" + dev + "/flags");
    if (!flags) {
      add(r, "device.can", CheckLevel::kFail, "CAN interface '" + dev + "' does not exist",
          "ip link add dev " + dev + " type vcan (a test bus), or load the adapter's driver");
    } else if ((std::strtoul(flags->c_str(), nullptr, 16) & 0x1U) == 0U) {
      add(r, "device.can", CheckLevel::kFail, "CAN interface '" + dev + "' is down",
          "ip link set " + dev +
              " up type can bitrate 1000000 (the drives' bitrate); a vcan: ip "
              "link set " +
              dev + " up");
    } else {
      add(r, "device.can", CheckLevel::kPass,
          "'" + dev + "' up (its bitrate is not checked here: ip -details link show " + dev + ")");
    }
  }
  if (c.robot_interface == RobotInterfaceKind::kRsi) {
    check_rsi_nic(r, c, root, o);
  }
  if (c.camera.kind == CameraKind::kV4l2) {
    const std::string dev = c.camera.v4l2.device;
    const std::string path =
        dev.empty() ? std::string() : root + dev.substr(dev.front() == '/' ? 1 : 0);
    if (!dev.empty() && is_char_device(path) && ::access(path.c_str(), R_OK | W_OK) != 0) {
      add(r, "device.v4l2", CheckLevel::kFail, dev + " is not readable and writable by this user",
          "the service runs in group video (SupplementaryGroups=video); by hand: adduser <user> "
          "video, log in again");
    } else if (!dev.empty() && is_char_device(path)) {
      add(r, "device.v4l2", CheckLevel::kPass,
          dev +
              " is a character device this user may open (formats are checked when the loop "
              "opens it)");
    } else {
      add(r, "device.v4l2", CheckLevel::kFail, dev + " is not a character device",
          "v4l2-ctl --list-devices; set camera.v4l2.device; the user needs group video");
    }
  }
  if (c.camera.kind == CameraKind::kAravis) {
    add(r, "device.gige", CheckLevel::kWarn,
        "the GigE camera '" + c.camera.aravis.device +
            "' is not looked for (discovery broadcasts on every interface)",
        "arv-tool-0.8 -a <camera address> on the camera's own interface");
  }
  if (c.trigger.kind == TriggerKind::kGpiod) {
    const std::string chip = c.trigger.gpiod.chip;
    const std::string path = chip.rfind("/dev/", 0) == 0 ? chip.substr(1) : "dev/" + chip;
    if (is_char_device(root + path) && ::access((root + path).c_str(), R_OK | W_OK) != 0) {
      add(r, "device.gpio", CheckLevel::kFail,
          "/" + path + " is not readable and writable by this user",
          "the package's udev rule (60-linetrack.rules) gives the GPIO chips to group linetrack: "
          "udevadm trigger --subsystem-match=gpio; by hand: adduser <user> linetrack");
    } else if (is_char_device(root + path)) {
      add(r, "device.gpio", CheckLevel::kPass,
          "/" + path + " (its lines are checked when the trigger opens it)");
    } else {
      add(r, "device.gpio", CheckLevel::kFail, "GPIO chip '" + chip + "' not found as /" + path,
          "gpiodetect; set trigger.chip");
    }
  }
}

}  // namespace

const char* level_name(CheckLevel level) noexcept {
  switch (level) {
    case CheckLevel::kPass:
      return "PASS";
    case CheckLevel::kWarn:
      return "WARN";
    case CheckLevel::kFail:
      return "FAIL";
  }
  return "FAIL";
}

bool DoctorReport::ok() const noexcept {
  return std::none_of(checks.begin(), checks.end(),
                      [](const DoctorCheck& c) { return c.level == CheckLevel::kFail; });
}

ProcessRights current_rights() {
  ProcessRights p;
  rlimit l{};
  if (getrlimit(RLIMIT_RTPRIO, &l) == 0) {
    p.rtprio_limit = l.rlim_cur == RLIM_INFINITY ? 99 : l.rlim_cur;
  }
  if (getrlimit(RLIMIT_MEMLOCK, &l) == 0) {
    p.memlock_unlimited = l.rlim_cur == RLIM_INFINITY;
    p.memlock_bytes = p.memlock_unlimited ? 0 : l.rlim_cur;
  }
  std::ifstream status("/proc/self/status");
  for (std::string line; std::getline(status, line);) {
    if (line.rfind("CapEff:", 0) == 0) {
      const std::uint64_t eff = std::strtoull(line.c_str() + 7, nullptr, 16);
      p.cap_sys_nice = ((eff >> 23U) & 1U) != 0U;  // CAP_SYS_NICE
      p.cap_ipc_lock = ((eff >> 14U) & 1U) != 0U;  // CAP_IPC_LOCK
    }
  }
  if (const char* u = std::getenv("USER"); u != nullptr) {
    p.user = u;
  }
  return p;
}

LatencyProbe probe_latency(const rt::ExecutiveConfig& executive,
                           std::chrono::nanoseconds duration) {
  LatencyProbe probe;
  // The loop's own statistics (TimingHistogram, as the run's summary reports them).
  auto late = std::make_unique<rt::TimingHistogram>();
  const std::int64_t n = std::max<std::int64_t>(duration / executive.period, 1);
  std::thread t([&] {
    rt::ExecutiveConfig c = executive;
    c.lock_memory = false;  // the probe measures the timer path, not the process's memory
    probe.sched_fifo = rt::prepare_loop_thread(c).sched_fifo;
    const drivers::MonotonicClock clock;
    const std::chrono::nanoseconds start = clock.now() + executive.period;
    for (std::int64_t k = 0; k < n; ++k) {
      const std::chrono::nanoseconds at = start + k * executive.period;
      drivers::sleep_until_monotonic(at);
      late->record(clock.now() - at);
    }
  });
  t.join();
  probe.wakeups = static_cast<std::int64_t>(late->count());
  probe.max_us = static_cast<double>(late->max().count()) * 1e-3;
  // The histogram gives a bucket's upper edge; never more than the largest seen.
  probe.p99_us = std::min(late->percentile_us(0.99), probe.max_us);
  return probe;
}

std::string interface_holding(const std::string& address) {
  in_addr want{};
  if (inet_pton(AF_INET, address.c_str(), &want) != 1) {
    return {};
  }
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) {
    return {};
  }
  std::string name;
  for (const ifaddrs* a = list; a != nullptr; a = a->ifa_next) {
    if (a->ifa_addr != nullptr && a->ifa_addr->sa_family == AF_INET &&
        reinterpret_cast<const sockaddr_in*>(a->ifa_addr)->sin_addr.s_addr == want.s_addr) {
      name = a->ifa_name;
      break;
    }
  }
  freeifaddrs(list);
  return name;
}

std::optional<std::uint32_t> nic_rx_coalesce_usecs(const std::string& nic) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    return std::nullopt;
  }
  ethtool_coalesce ec{};
  ec.cmd = ETHTOOL_GCOALESCE;
  ifreq ifr{};
  std::snprintf(ifr.ifr_name, sizeof(ifr.ifr_name), "%s", nic.c_str());
  ifr.ifr_data = reinterpret_cast<char*>(&ec);
  const int rc = ::ioctl(fd, SIOCETHTOOL, &ifr);
  ::close(fd);
  if (rc != 0) {
    return std::nullopt;
  }
  return ec.rx_coalesce_usecs;
}

DoctorReport run_doctor(const AppConfig& config, const DoctorOptions& options,
                        const ProcessRights& rights) {
  DoctorReport r;
  const std::string root =
      options.root.empty() || options.root.back() == '/' ? options.root : options.root + "/";
  check_kernel(r, root);
  check_cpu(r, root, config.executive.cpu);
  check_rights(r, config, rights);
  check_devices(r, config, root, options);
  if (options.probe.count() <= 0) {
    add(r, "loop.latency", CheckLevel::kWarn, "not measured (--probe 0)",
        "linetrack doctor --probe 10");
    return r;
  }
  const LatencyProbe p = probe_latency(config.executive, options.probe);
  r.probe = p;
  const double period_us = static_cast<double>(config.executive.period.count()) * 1e-3;
  std::ostringstream d;
  d << std::fixed << std::setprecision(0) << p.wakeups << " wake-ups on the " << period_us
    << " us period"
    << (p.sched_fifo ? " at SCHED_FIFO " + std::to_string(config.executive.priority)
                     : " without SCHED_FIFO")
    << ": late by p99 " << p.p99_us << " us, max " << p.max_us << " us";
  // The budget: the cycle's own work must fit after the wake-up; a tenth of the period for the
  // wake-up is what a tuned PREEMPT_RT host keeps (tens of us on a 4 ms cycle).
  const CheckLevel level = p.max_us < 0.1 * period_us   ? CheckLevel::kPass
                           : p.max_us < 0.5 * period_us ? CheckLevel::kWarn
                                                        : CheckLevel::kFail;
  add(r, "loop.latency", level, d.str() + " (budget: max below 10 % of the period)",
      "the checks above (PREEMPT_RT, isolation, governor, C-states, throttling), then rerun; "
      "cyclictest -m -p" +
          std::to_string(config.executive.priority) + " for a longer look");
  return r;
}

void print_doctor_text(std::ostream& os, const DoctorReport& report) {
  for (const DoctorCheck& c : report.checks) {
    os << level_name(c.level) << "  " << std::left << std::setw(22) << c.name << c.detail << "\n";
    if (!c.fix.empty()) {
      os << "      fix: " << c.fix << "\n";
    }
  }
  const auto count = [&](CheckLevel l) {
    return std::count_if(report.checks.begin(), report.checks.end(),
                         [l](const DoctorCheck& c) { return c.level == l; });
  };
  os << "doctor: " << count(CheckLevel::kPass) << " PASS, " << count(CheckLevel::kWarn) << " WARN, "
     << count(CheckLevel::kFail) << " FAIL\n";
}

void print_doctor_json(std::ostream& os, const DoctorReport& report) {
  nlohmann::json checks = nlohmann::json::array();
  for (const DoctorCheck& c : report.checks) {
    checks.push_back(
        {{"name", c.name}, {"level", level_name(c.level)}, {"detail", c.detail}, {"fix", c.fix}});
  }
  nlohmann::json j = {{"ok", report.ok()}, {"checks", checks}};
  if (report.probe) {
    j["latency_probe"] = {{"wakeups", report.probe->wakeups},
                          {"p99_us", report.probe->p99_us},
                          {"max_us", report.probe->max_us},
                          {"sched_fifo", report.probe->sched_fifo}};
  }
  os << j.dump() << "\n";
}

}  // namespace linetrack::firmware
