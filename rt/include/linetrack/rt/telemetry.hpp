#pragma once
/// @file
/// The telemetry thread (SCHED_OTHER): drains the loop's timing ring and log ring, keeps the
/// timing histograms and logs with spdlog. Nothing here runs on the RT path; the loop only
/// pushes into the rings (try_push_rt, dropped and counted when full).

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <thread>

#include "linetrack/rt/executive.hpp"
#include "linetrack/rt/spsc_ring.hpp"
#include "linetrack/rt/timing.hpp"

namespace linetrack::rt {

/// What the loop wants logged; fixed size so that it can travel through a ring.
enum class LogEvent : std::uint8_t {
  kStarted,
  kOverrun,
  kStopRequested,
  kStopped,
  kRowsFailed,
  kIkFailure,
  kRecordsDropped,
};
inline constexpr std::size_t kLogEventCount = 7;
struct LogRecord {
  std::int64_t tick = 0;
  LogEvent event = LogEvent::kStarted;
  double value = 0.0;
};
using LogRing = SpscRing<LogRecord, 1024>;

struct TimingSummary {
  TimingHistogram wakeup_latency;
  TimingHistogram compute;
  std::uint64_t overruns = 0;
  std::uint64_t samples_dropped = 0;
  std::uint64_t logs_dropped = 0;
  /// Per LogEvent: written to the log, and left out by the rate limit (at most one line per
  /// event kind per rate-limit interval; the next line says how many were left out).
  std::array<std::uint64_t, kLogEventCount> events_logged{};
  std::array<std::uint64_t, kLogEventCount> events_suppressed{};
};

class Telemetry {
 public:
  /// @p log_interval: how often the timing so far is logged; @p rate_limit: the least time
  /// between two log lines of the same event kind (overruns, failed rows, dropped records come
  /// every cycle when they come at all).
  explicit Telemetry(std::chrono::milliseconds log_interval = std::chrono::milliseconds(1000),
                     std::chrono::milliseconds rate_limit = std::chrono::milliseconds(1000));
  ~Telemetry();
  Telemetry(const Telemetry&) = delete;
  Telemetry& operator=(const Telemetry&) = delete;

  TimingRing& timing() noexcept { return *timing_; }
  LogRing& log() noexcept { return *log_; }

  void start();
  /// Drains the rings, then joins.
  void stop();
  /// The histograms (call after stop()).
  [[nodiscard]] const TimingSummary& summary() const noexcept { return *summary_; }

 private:
  void run();
  bool drain();
  void log_event(const LogRecord& r);
  void flush_suppressed();

  std::chrono::milliseconds log_interval_;
  std::chrono::milliseconds rate_limit_;
  std::array<std::chrono::steady_clock::time_point, kLogEventCount> last_logged_{};
  std::array<std::uint64_t, kLogEventCount> pending_suppressed_{};
  std::unique_ptr<TimingRing> timing_;
  std::unique_ptr<LogRing> log_;
  std::unique_ptr<TimingSummary> summary_;
  std::atomic<bool> running_{false};
  std::thread thread_;
};

}  // namespace linetrack::rt
