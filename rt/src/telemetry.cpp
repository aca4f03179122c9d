#include "linetrack/rt/telemetry.hpp"

#include <pthread.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

namespace linetrack::rt {
namespace {

const char* name(LogEvent e) {
  switch (e) {
    case LogEvent::kStarted:
      return "loop started";
    case LogEvent::kOverrun:
      return "overrun (compute us)";
    case LogEvent::kStopRequested:
      return "stop requested: bringing the robot to a controlled stop";
    case LogEvent::kStopped:
      return "robot at rest, loop stopped";
    case LogEvent::kRowsFailed:
      return "image rows failed in this frame:";
    case LogEvent::kIkFailure:
      return "inverse kinematics failed, setpoint held";
    case LogEvent::kRecordsDropped:
      return "adaptation ring full, records dropped so far:";
  }
  return "event";
}

/// Telemetry logs to stderr: stdout carries the run's summary (possibly JSON).
std::shared_ptr<spdlog::logger> logger() {
  static const std::shared_ptr<spdlog::logger> log = [] {
    auto existing = spdlog::get("linetrack");
    return existing ? existing : spdlog::stderr_color_mt("linetrack");
  }();
  return log;
}

}  // namespace

Telemetry::Telemetry(std::chrono::milliseconds log_interval, std::chrono::milliseconds rate_limit)
    : log_interval_(log_interval),
      rate_limit_(rate_limit),
      timing_(std::make_unique<TimingRing>()),
      log_(std::make_unique<LogRing>()),
      summary_(std::make_unique<TimingSummary>()) {}

Telemetry::~Telemetry() { stop(); }

void Telemetry::start() {
  if (running_.exchange(true)) {
    return;
  }
  thread_ = std::thread([this] {
    (void)pthread_setname_np(pthread_self(), "lt-telemetry");
    run();
  });
}

void Telemetry::stop() {
  if (!running_.exchange(false)) {
    return;
  }
  if (thread_.joinable()) {
    thread_.join();
  }
  flush_suppressed();
  summary_->samples_dropped = timing_->dropped();
  summary_->logs_dropped = log_->dropped();
}

void Telemetry::log_event(const LogRecord& r) {
  const auto i = static_cast<std::size_t>(r.event);
  const auto now = std::chrono::steady_clock::now();
  // Start, stop and stop requests are once per run: always logged.
  const bool limited = r.event == LogEvent::kOverrun || r.event == LogEvent::kRowsFailed ||
                       r.event == LogEvent::kIkFailure || r.event == LogEvent::kRecordsDropped;
  if (limited && summary_->events_logged[i] > 0 && now - last_logged_[i] < rate_limit_) {
    ++summary_->events_suppressed[i];
    ++pending_suppressed_[i];
    return;
  }
  if (pending_suppressed_[i] > 0) {
    logger()->warn("[loop tick {}] {} {} ({} more since the last line)", r.tick, name(r.event),
                   r.value, pending_suppressed_[i]);
  } else if (limited) {
    logger()->warn("[loop tick {}] {} {}", r.tick, name(r.event), r.value);
  } else {
    logger()->info("[loop tick {}] {} {}", r.tick, name(r.event), r.value);
  }
  pending_suppressed_[i] = 0;
  last_logged_[i] = now;
  ++summary_->events_logged[i];
}

void Telemetry::flush_suppressed() {
  for (std::size_t i = 0; i < kLogEventCount; ++i) {
    if (pending_suppressed_[i] > 0) {
      logger()->warn("{}: {} more not logged (rate limit)", name(static_cast<LogEvent>(i)),
                     pending_suppressed_[i]);
      pending_suppressed_[i] = 0;
    }
  }
}

bool Telemetry::drain() {
  bool any = false;
  TimingSample t;
  while (timing_->try_pop(t)) {
    summary_->wakeup_latency.record(t.wakeup_latency);
    summary_->compute.record(t.compute);
    summary_->overruns += t.overrun ? 1 : 0;
    if (t.overrun) {
      log_event(
          LogRecord{t.tick, LogEvent::kOverrun, static_cast<double>(t.compute.count()) * 1e-3});
    }
    any = true;
  }
  LogRecord r;
  while (log_->try_pop(r)) {
    log_event(r);
    any = true;
  }
  return any;
}

void Telemetry::run() {
  auto next_log = std::chrono::steady_clock::now() + log_interval_;
  while (running_.load(std::memory_order_acquire)) {
    if (!drain()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    if (std::chrono::steady_clock::now() >= next_log) {
      next_log += log_interval_;
      const TimingSummary& s = *summary_;
      logger()->info(
          "loop: {} cycles, wake-up latency p99 {} us max {:.1f} us, compute p99 {} us "
          "max {:.1f} us, {} overruns",
          s.compute.count(), s.wakeup_latency.percentile_us(0.99),
          static_cast<double>(s.wakeup_latency.max().count()) * 1e-3, s.compute.percentile_us(0.99),
          static_cast<double>(s.compute.max().count()) * 1e-3, s.overruns);
    }
  }
  drain();
}

}  // namespace linetrack::rt
