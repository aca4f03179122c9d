#pragma once
/// @file
/// The RT executive: a periodic loop on a LoopClock that wakes at start + n x period (absolute
/// sleeps, so the schedule never drifts), runs one CycleBody step per slot, measures wake-up
/// latency and compute time without allocating, and applies the overrun policy.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <string>

#include "linetrack/drivers/cycle_source.hpp"
#include "linetrack/rt/loop_clock.hpp"
#include "linetrack/rt/spsc_ring.hpp"

namespace linetrack::rt {

enum class OverrunPolicy : std::uint8_t {
  kContinue,  ///< count the overrun and continue on the next free slot of the grid
  kFault,     ///< fault after max_consecutive_overruns overruns in a row
};

struct ExecutiveConfig {
  std::chrono::nanoseconds period{4'000'000};
  int priority = 80;  ///< SCHED_FIFO priority of the loop thread; 0 keeps SCHED_OTHER
  int cpu = -1;       ///< CPU the loop thread is pinned to; -1: no affinity
  bool lock_memory = true;
  std::size_t prefault_stack_bytes = std::size_t{256} * 1024;
  OverrunPolicy overrun_policy = OverrunPolicy::kContinue;
  std::uint32_t max_consecutive_overruns = 10;
  /// After the overrun policy faulted, the body gets cycles with StopRequest::kOverrunFault to
  /// bring the robot to rest, for at most this long (slots of the grid, skipped ones included);
  /// then run() reports kFault even if the body did not stop. A bound for a body that never
  /// stops: the body's own controlled stop should end well before it.
  std::chrono::nanoseconds fault_stop_time{std::chrono::seconds(5)};
  /// Start of slot 0 on the clock, fixed beforehand so that the slots lie on a grid started
  /// elsewhere (a camera's trigger grid); if that instant has passed when run() begins, the next
  /// start + n x period after it. 0: one period after run() begins.
  std::chrono::nanoseconds start{0};
  /// Fault injection (the service watchdog's test): at this cycle the loop thread stops making
  /// progress for good, as a loop stuck in a driver call would. -1: never.
  std::int64_t stall_at_cycle = -1;
};

/// What prepare_loop_thread() achieved; problems lists what failed (empty: fully RT).
struct RtSetup {
  bool preempt_rt = false;  ///< /sys/kernel/realtime reads 1
  bool sched_fifo = false;
  bool affinity = false;
  bool memory_locked = false;
  std::string problems;
  [[nodiscard]] bool realtime() const noexcept { return sched_fifo && memory_locked; }
};

/// Call in the loop thread before run(): scheduling class and priority, affinity, mlockall and
/// a prefaulted stack. Not RT (setup time).
RtSetup prepare_loop_thread(const ExecutiveConfig& config);

enum class CycleAction : std::uint8_t { kContinue, kStop };

/// Why the executive asks the body to stop; the body decides how (the executive knows nothing
/// of robots) and returns kStop once it is safe to end the loop.
enum class StopRequest : std::uint8_t {
  kNone,
  kSignal,        ///< the stop flag was set (SIGINT/SIGTERM)
  kOverrunFault,  ///< the overrun policy faulted; run() will report kFault after the stop
};

class CycleBody {
 public:
  virtual ~CycleBody() = default;
  /// One step in slot @p tick (its start is start + tick x period). @p stop: a stop was asked
  /// for (and is asked again every cycle until the body returns kStop); the body brings the
  /// robot to a controlled stop and returns kStop when it is at rest. RT-safe.
  virtual CycleAction cycle_rt(std::int64_t tick, StopRequest stop) noexcept = 0;
};

/// Per-cycle timing, handed to the telemetry thread through a ring.
struct TimingSample {
  std::int64_t tick = 0;
  std::chrono::nanoseconds wakeup_latency{};
  std::chrono::nanoseconds compute{};
  bool overrun = false;
};
using TimingRing = SpscRing<TimingSample, 4096>;

enum class ExecutiveResult : std::uint8_t { kStopped, kFault };

struct ExecutiveStats {
  std::uint64_t cycles = 0;
  std::uint64_t overruns = 0;
  std::uint64_t skipped_slots = 0;
  std::uint32_t max_consecutive_overruns = 0;
  std::int64_t last_tick = -1;
  /// The slot whose overrun made the policy fault (-1: none), the stop cycles the body got
  /// after it, and whether the body ended them itself (kStop) rather than the time bound.
  std::int64_t fault_tick = -1;
  std::uint64_t fault_stop_cycles = 0;
  bool fault_stop_completed = false;
};

class Executive {
 public:
  Executive(const ExecutiveConfig& config, LoopClock& clock) : config_(config), clock_(clock) {}

  /// Runs until the body returns kStop (kStopped), or, once the overrun policy faulted, until
  /// the body returns kStop after its stop cycles or ExecutiveConfig::fault_stop_time passed
  /// (kFault). @p timing (optional) receives one sample per cycle (dropped when full); @p stop
  /// (optional) is polled once per cycle. RT-safe after prepare_loop_thread().
  ExecutiveResult run(CycleBody& body, TimingRing* timing, const std::atomic<bool>* stop) noexcept;

  [[nodiscard]] const ExecutiveStats& stats() const noexcept { return stats_; }
  /// Cycles completed so far, readable from any thread while run() goes on (the service
  /// watchdog is fed only while it advances). Lock-free.
  [[nodiscard]] std::uint64_t progress() const noexcept {
    return progress_.load(std::memory_order_relaxed);
  }
  /// Start of slot 0 on the clock (valid once run() started; with a cycle source: once its
  /// first cycle arrived).
  [[nodiscard]] std::chrono::nanoseconds start() const noexcept { return start_; }

  /// Clocked by @p source (not owned; null: the executive's own grid): every cycle starts when
  /// the source's wake returns, tick n is the source's tick minus its first; a jump of the
  /// source's tick counts as skipped slots; an overrun is a cycle that ends more than a period
  /// after its wake's start. Setup time.
  void set_cycle_source(drivers::CycleSource* source) noexcept { source_ = source; }
  /// Cycles the source's event did not arrive for (the body ran them without it).
  [[nodiscard]] std::uint64_t source_misses() const noexcept { return source_misses_; }
  /// The cycle the body runs now came without the source's event (its bounded wait ended
  /// first): a robot that clocks the loop sent nothing this cycle, so it cannot take this
  /// cycle's setpoint in time. For the body, during its cycle. RT-safe.
  [[nodiscard]] bool source_event_missing() const noexcept { return source_missing_now_; }

 private:
  ExecutiveConfig config_;
  LoopClock& clock_;
  ExecutiveStats stats_;
  std::atomic<std::uint64_t> progress_{0};
  static_assert(std::atomic<std::uint64_t>::is_always_lock_free);
  std::chrono::nanoseconds start_{0};
  drivers::CycleSource* source_ = nullptr;
  std::uint64_t source_misses_ = 0;
  bool source_missing_now_ = false;
};

}  // namespace linetrack::rt
