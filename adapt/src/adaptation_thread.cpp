#include "linetrack/adapt/adaptation_thread.hpp"

#include <pthread.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <chrono>

namespace linetrack::adapt {

AdaptationThread::AdaptationThread(Adaptation& adaptation, int nice)
    : adaptation_(adaptation),
      nice_(nice),
      ring_(std::make_unique<Ring>()),
      parameters_(std::make_unique<Parameters>()),
      feedforward_buffer_(std::make_unique<FeedforwardBuffer>()),
      estimates_(std::make_unique<Estimates>()) {
  parameters_->write(adaptation_.params());
}

void AdaptationThread::set_feedforward(FeedforwardAdaptation* feedforward) {
  if (started_) {
    return;
  }
  feedforward_ = feedforward;
  if (feedforward_ != nullptr) {
    feedforward_buffer_->write(feedforward_->model());
  }
}

AdaptationThread::~AdaptationThread() { stop(); }

void AdaptationThread::start() {
  if (started_) {
    return;
  }
  started_ = true;
  running_.store(true, std::memory_order_release);
  thread_ = std::thread([this] {
    (void)pthread_setname_np(pthread_self(), "lt-adapt");
    run();
  });
}

void AdaptationThread::stop() {
  if (!running_.exchange(false)) {
    return;
  }
  if (thread_.joinable()) {
    thread_.join();
  }
}

void AdaptationThread::run() {
  // Lower priority than the loop: a positive niceness for this thread only (Linux: per tid).
  (void)setpriority(PRIO_PROCESS, static_cast<id_t>(::syscall(SYS_gettid)), nice_);
  rt::CycleRecord record;
  int idle = 0;
  while (true) {
    if (ring_->try_pop(record)) {
      idle = 0;
      if (hook_) {
        hook_(record);
      }
      const std::uint64_t estimates_before = adaptation_.estimates();
      if (adaptation_.consume(record)) {
        parameters_->write(adaptation_.params());
        published_.fetch_add(1, std::memory_order_release);
      }
      if (adaptation_.estimates() != estimates_before) {
        estimates_->write(EstimateReport{adaptation_.estimates(), adaptation_.last_estimate_tick(),
                                         adaptation_.last_estimate(), adaptation_.params()});
      }
      if (feedforward_ != nullptr && !feedforward_failed_.load(std::memory_order_relaxed)) {
        try {
          if (feedforward_->consume(record)) {
            feedforward_buffer_->write(feedforward_->model());
            feedforward_published_.fetch_add(1, std::memory_order_release);
          }
        } catch (...) {
          // Out of memory in a refit: nothing more is published, the loop keeps its model.
          feedforward_failed_.store(true, std::memory_order_release);
        }
      }
      consumed_.fetch_add(1, std::memory_order_release);
      continue;
    }
    if (!running_.load(std::memory_order_acquire)) {
      break;  // stop() asked and the ring is drained
    }
    if (++idle < 64) {
      std::this_thread::yield();
    } else {
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  }
}

}  // namespace linetrack::adapt
