#include "linetrack/rt/executive.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>

namespace linetrack::rt {

std::chrono::nanoseconds MonotonicClock::now_rt() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return std::chrono::seconds(ts.tv_sec) + std::chrono::nanoseconds(ts.tv_nsec);
}

void MonotonicClock::sleep_until_rt(std::chrono::nanoseconds deadline) noexcept {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(deadline.count() / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(deadline.count() % 1'000'000'000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    // A signal woke us early: the deadline is absolute, so sleeping again is exact.
  }
}

namespace {

[[gnu::noinline]] void prefault_stack(std::size_t bytes) {
  // Touch the pages the loop may use so that no page fault happens on the RT path.
  constexpr std::size_t kChunk = 4096;
  unsigned char page[kChunk];
  std::memset(page, 0, sizeof(page));
  asm volatile("" : : "r"(page) : "memory");  // keep the writes
  if (bytes > kChunk) {
    prefault_stack(bytes - kChunk);
  }
}

std::string rlimit_text(int resource) {
  rlimit l{};
  if (getrlimit(resource, &l) != 0) {
    return "unknown";
  }
  return l.rlim_cur == RLIM_INFINITY ? std::string("unlimited") : std::to_string(l.rlim_cur);
}

}  // namespace

RtSetup prepare_loop_thread(const ExecutiveConfig& config) {
  RtSetup s;
  {
    std::ifstream rt("/sys/kernel/realtime");
    int v = 0;
    s.preempt_rt = rt && (rt >> v) && v == 1;
  }
  if (!s.preempt_rt) {
    s.problems += "kernel is not PREEMPT_RT (/sys/kernel/realtime); ";
  }
  if (config.priority > 0) {
    sched_param p{};
    p.sched_priority = config.priority;
    const int err = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p);
    s.sched_fifo = err == 0;
    if (err != 0) {
      s.problems +=
          std::string("SCHED_FIFO ") + std::to_string(config.priority) + ": " + std::strerror(err);
      if (err == EPERM) {
        // Say which limit is missing and where it is set, in the operator's words.
        s.problems += " (RLIMIT_RTPRIO is " + rlimit_text(RLIMIT_RTPRIO) +
                      ", needs >= " + std::to_string(config.priority) +
                      ": LimitRTPRIO= in the service unit, or rtprio in "
                      "/etc/security/limits.d/ for a login; or AmbientCapabilities=CAP_SYS_NICE)";
      }
      s.problems += "; ";
    }
  }
  if (config.cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(static_cast<unsigned>(config.cpu), &set);
    const int err = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
    s.affinity = err == 0;
    if (err != 0) {
      s.problems +=
          "affinity to CPU " + std::to_string(config.cpu) + ": " + std::strerror(err) + "; ";
    }
  }
  if (config.lock_memory) {
    s.memory_locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    if (!s.memory_locked) {
      const int e = errno;
      s.problems += std::string("mlockall: ") + std::strerror(e);
      if (e == ENOMEM || e == EPERM) {
        s.problems += " (RLIMIT_MEMLOCK is " + rlimit_text(RLIMIT_MEMLOCK) +
                      ", needs unlimited: LimitMEMLOCK=infinity in the service unit, or memlock "
                      "in /etc/security/limits.d/ for a login; or "
                      "AmbientCapabilities=CAP_IPC_LOCK)";
      }
      s.problems += "; ";
    }
  }
  prefault_stack(config.prefault_stack_bytes);
  return s;
}

ExecutiveResult Executive::run(CycleBody& body, TimingRing* timing,
                               const std::atomic<bool>* stop) noexcept {
  const std::chrono::nanoseconds period = config_.period;
  // Slot 0 starts one period from now (or at the configured start); every later slot is
  // start + n x period.
  const std::chrono::nanoseconds now = clock_.now_rt();
  start_ = now + period;
  if (config_.start.count() != 0) {
    start_ = config_.start;
    if (start_ <= now) {
      start_ += ((now - start_) / period + 1) * period;  // stays on the grid
    }
  }
  std::uint32_t consecutive = 0;
  std::int64_t n = 0;
  std::int64_t source_tick0 = 0;
  drivers::CycleWake source_wake;
  bool wake_in_hand = false;
  if (source_ != nullptr) {
    // The master clocks the loop: slot 0 is its first cycle from here.
    const drivers::CycleWake first = source_->wait_cycle_rt();
    source_tick0 = first.tick;
    start_ = first.start;
    source_wake = first;
    wake_in_hand = true;
  }
  // Once the overrun policy faulted: the last slot in which the body still gets a stop cycle.
  // Returning at the fault would leave the robot with the last (moving) setpoint; the body
  // brakes it instead, within a bound so that a body that never stops cannot hold the loop.
  std::int64_t fault_deadline = -1;
  while (true) {
    std::chrono::nanoseconds target = start_ + n * period;
    if (source_ != nullptr) {
      if (!wake_in_hand) {
        source_wake = source_->wait_cycle_rt();
      }
      wake_in_hand = false;
      const std::int64_t tick = source_wake.tick - source_tick0;
      if (tick > n) {
        stats_.skipped_slots += static_cast<std::uint64_t>(tick - n);
      }
      n = std::max(n, tick);
      source_misses_ += source_wake.arrived ? 0 : 1;
      source_missing_now_ = !source_wake.arrived;
      target = source_wake.start;
    } else {
      clock_.sleep_until_rt(target);
    }
    const std::chrono::nanoseconds wake = clock_.now_rt();
    StopRequest request = StopRequest::kNone;
    if (fault_deadline >= 0) {
      request = StopRequest::kOverrunFault;  // the stronger reason: a signal does not mask it
    } else if (stop != nullptr && stop->load(std::memory_order_relaxed)) {
      request = StopRequest::kSignal;
    }
    const CycleAction action = body.cycle_rt(n, request);
    const std::chrono::nanoseconds end = clock_.now_rt();
    ++stats_.cycles;
    stats_.last_tick = n;
    progress_.store(stats_.cycles, std::memory_order_relaxed);
    // Counted in cycles run, not slots: skipped slots (an overrun, a late master) neither step
    // over the stall nor bring it earlier, so the drives see a known count of SYNCs before it.
    if (config_.stall_at_cycle >= 0 &&
        stats_.cycles > static_cast<std::uint64_t>(config_.stall_at_cycle)) {
      // Fault injection only: the thread makes no progress any more (as if stuck in a driver
      // call); a supervisor (the service watchdog) must notice it and end the process.
      while (true) {
        clock_.sleep_until_rt(end + std::chrono::hours(24));
      }
    }
    const bool overrun = end > target + period;
    if (timing != nullptr) {
      (void)timing->try_push_rt(TimingSample{n, wake - target, end - wake, overrun});
    }
    if (fault_deadline >= 0) {
      ++stats_.fault_stop_cycles;
    }
    if (action == CycleAction::kStop) {
      stats_.fault_stop_completed = fault_deadline >= 0;
      return fault_deadline >= 0 ? ExecutiveResult::kFault : ExecutiveResult::kStopped;
    }
    std::int64_t next = n + 1;
    if (overrun) {
      ++stats_.overruns;
      ++consecutive;
      stats_.max_consecutive_overruns = std::max(stats_.max_consecutive_overruns, consecutive);
      if (config_.overrun_policy == OverrunPolicy::kFault && fault_deadline < 0 &&
          consecutive >= config_.max_consecutive_overruns) {
        stats_.fault_tick = n;
        fault_deadline = n + std::max<std::int64_t>(1, config_.fault_stop_time / period);
      }
      // Continue on the next slot that has not begun yet: the grid stays start + n x period
      // (also while stopping after a fault: overruns there are counted, not faulted again).
      if (source_ == nullptr) {
        next = (end - start_) / period + 1;
        stats_.skipped_slots += static_cast<std::uint64_t>(next - n - 1);
      }  // with a cycle source the next wake says which cycle is next
    } else {
      consecutive = 0;
    }
    if (fault_deadline >= 0 && next > fault_deadline) {
      return ExecutiveResult::kFault;  // the bound passed: the body had its chance
    }
    n = next;
  }
}

}  // namespace linetrack::rt
