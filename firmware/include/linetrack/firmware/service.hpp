#pragma once
/// @file
/// The service manager's side of a run: systemd's notification protocol (sd_notify(3), through
/// libsystemd) and the supervision that feeds its watchdog only while the loop makes progress.
///
/// Under `Type=notify` the service is READY once the loop has completed its first cycle; with
/// `WatchdogSec=` the ordinary thread that waits for the loop sends WATCHDOG=1 only when the
/// loop's cycle count advanced since the previous ping. A loop that stalls (stuck in a driver
/// call, starved) thus gets the service killed by systemd, and the robot stops on its own
/// timeouts (RSI: the controller's missed-packet limit; CANopen: the drives' SYNC/heartbeat
/// watch). The RT thread never calls into this: it only advances an atomic counter.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <string>

namespace linetrack::firmware {

class ServiceNotifier {
 public:
  /// From the environment systemd sets for the service (NOTIFY_SOCKET, WATCHDOG_USEC and
  /// WATCHDOG_PID); inactive (every call a no-op) when started by hand.
  ServiceNotifier();

  [[nodiscard]] bool active() const noexcept { return active_; }
  /// The watchdog interval systemd asks for (WatchdogSec=); 0: no watchdog.
  [[nodiscard]] std::chrono::microseconds watchdog_interval() const noexcept { return watchdog_; }

  void ready(const std::string& status) const;
  void status(const std::string& status) const;
  void watchdog() const;
  void stopping(const std::string& status) const;

 private:
  void send(const std::string& message) const;
  bool active_ = false;
  std::chrono::microseconds watchdog_{0};
};

struct SupervisionReport {
  bool ready_sent = false;
  std::uint64_t watchdog_pings = 0;
  bool stopping_sent = false;
};

/// Waits (in the calling, ordinary thread) until @p done is set by the loop's thread: READY=1
/// after the first completed cycle, WATCHDOG=1 at half the watchdog interval while @p progress
/// (the executive's cycle count) advances, STOPPING=1 once @p stop is set. Returns at once when
/// @p notifier is inactive (the caller then simply joins).
SupervisionReport supervise_loop(const ServiceNotifier& notifier,
                                 const std::function<std::uint64_t()>& progress,
                                 const std::atomic<bool>& done, const std::atomic<bool>* stop);

}  // namespace linetrack::firmware
