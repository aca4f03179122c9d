#pragma once
// Private to firmware/: what the simulator processes (linetrack-drivesim, linetrack-robotsim),
// the loop's peers in tests, share at start-up.
#include <sched.h>

#include <csignal>
#include <iostream>

namespace linetrack::firmware {

/// SIGINT and SIGTERM call @p handler (which sets the process's stop flag).
inline void install_stop_handler(void (*handler)(int)) {
  struct sigaction sa {};
  sa.sa_handler = handler;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

/// SCHED_FIFO @p priority for the whole process (0: normal scheduling); a refusal is a warning
/// naming @p program, and the process runs on at normal priority.
inline void set_fifo_priority(int priority, const char* program) {
  if (priority <= 0) {
    return;
  }
  sched_param sp{};
  sp.sched_priority = priority;
  if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) {
    std::cerr << program << ": warning: SCHED_FIFO " << priority << " refused\n";
  }
}

}  // namespace linetrack::firmware
