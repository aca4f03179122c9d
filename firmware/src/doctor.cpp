#include "linetrack/firmware/doctor.hpp"

#include <pthread.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "doctor_checks.hpp"
#include "linetrack/drivers/clock.hpp"
#include "linetrack/rt/executive.hpp"
#include "linetrack/rt/timing.hpp"

namespace linetrack::firmware {
namespace detail {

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

void add(DoctorReport& r, std::string name, CheckLevel level, std::string detail, std::string fix) {
  r.checks.push_back(DoctorCheck{std::move(name), level, std::move(detail),
                                 level == CheckLevel::kPass ? std::string() : std::move(fix)});
}

}  // namespace detail

namespace {

using namespace detail;  // NOLINT(google-build-using-namespace)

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
