#include "linetrack/firmware/service.hpp"

#include <systemd/sd-daemon.h>

#include <algorithm>
#include <cstdlib>
#include <thread>

namespace linetrack::firmware {

ServiceNotifier::ServiceNotifier() {
  const char* socket = std::getenv("NOTIFY_SOCKET");
  active_ = socket != nullptr && socket[0] != '\0';
  std::uint64_t usec = 0;
  // 0 = unset_environment: a child process (a peer we start) must not ping for us.
  if (active_ && sd_watchdog_enabled(0, &usec) > 0) {
    watchdog_ = std::chrono::microseconds(static_cast<std::int64_t>(usec));
  }
}

void ServiceNotifier::send(const std::string& message) const {
  if (active_) {
    (void)sd_notify(0, message.c_str());
  }
}

void ServiceNotifier::ready(const std::string& status) const { send("READY=1\nSTATUS=" + status); }
void ServiceNotifier::status(const std::string& status) const { send("STATUS=" + status); }
void ServiceNotifier::watchdog() const { send("WATCHDOG=1"); }
void ServiceNotifier::stopping(const std::string& status) const {
  send("STOPPING=1\nSTATUS=" + status);
}

SupervisionReport supervise_loop(const ServiceNotifier& notifier,
                                 const std::function<std::uint64_t()>& progress,
                                 const std::atomic<bool>& done, const std::atomic<bool>* stop) {
  SupervisionReport r;
  if (!notifier.active()) {
    return r;
  }
  using Clock = std::chrono::steady_clock;
  const std::chrono::microseconds wd = notifier.watchdog_interval();
  // Poll often enough to ping at half the interval (systemd's advice) and to report READY soon.
  const std::chrono::microseconds poll =
      wd.count() > 0
          ? std::clamp(wd / 8, std::chrono::microseconds(1000), std::chrono::microseconds(100'000))
          : std::chrono::microseconds(50'000);
  std::uint64_t pinged_at = 0;  // the progress count at the last ping
  Clock::time_point last_ping = Clock::now();
  while (!done.load(std::memory_order_acquire)) {
    std::this_thread::sleep_for(poll);
    const std::uint64_t p = progress();
    if (!r.ready_sent && p > 0) {
      notifier.ready("loop running");
      r.ready_sent = true;
      if (wd.count() > 0) {
        notifier.watchdog();
        ++r.watchdog_pings;
        pinged_at = p;
        last_ping = Clock::now();
      }
    }
    if (!r.stopping_sent && stop != nullptr && stop->load(std::memory_order_relaxed)) {
      notifier.stopping("stop requested: braking the arm to rest");
      r.stopping_sent = true;
    }
    // Only a loop that advanced since the last ping keeps the service alive.
    if (wd.count() > 0 && p > pinged_at && Clock::now() - last_ping >= wd / 2) {
      notifier.watchdog();
      ++r.watchdog_pings;
      pinged_at = p;
      last_ping = Clock::now();
    }
  }
  return r;
}

}  // namespace linetrack::firmware
