#pragma once
/// @file
/// The adaptation thread: pops the loop's cycle records from a bounded SPSC ring, runs the
/// Adaptation on them and publishes each new parameter set through the lock-free double buffer.
/// It runs at a lower priority than the loop; the loop never waits for it (a full ring drops
/// the record and counts it).

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <thread>

#include "linetrack/adapt/adaptation.hpp"
#include "linetrack/adapt/feedforward_adaptation.hpp"
#include "linetrack/control/calibration.hpp"
#include "linetrack/rt/cycle.hpp"
#include "linetrack/rt/double_buffer.hpp"
#include "linetrack/rt/spsc_ring.hpp"

namespace linetrack::adapt {

/// The adaptation's newest estimate as the live view shows it (firmware/live_server.hpp).
struct EstimateReport {
  std::uint64_t count = 0;  ///< estimates made so far (0: none yet)
  std::int64_t tick = -1;   ///< the cycle whose record completed it
  RotationEstimate rotation;
  control::CalibrationParams params;  ///< the parameter set published after it
};

class AdaptationThread {
 public:
  static constexpr std::size_t kRingCapacity = 512;
  using Ring = rt::SpscRing<rt::CycleRecord, kRingCapacity>;
  using Parameters = rt::DoubleBuffer<control::CalibrationParams>;
  using FeedforwardBuffer = rt::DoubleBuffer<control::FeedforwardModel>;
  using Estimates = rt::DoubleBuffer<EstimateReport>;

  /// @p nice: niceness of the thread (SCHED_OTHER), above the loop's priority.
  AdaptationThread(Adaptation& adaptation, int nice);
  ~AdaptationThread();
  AdaptationThread(const AdaptationThread&) = delete;
  AdaptationThread& operator=(const AdaptationThread&) = delete;

  /// Loop side (producer). RT-safe.
  Ring& ring() noexcept { return *ring_; }
  /// Loop side (reader: read_rt()). RT-safe.
  Parameters& parameters() noexcept { return *parameters_; }

  /// Before start(), optional: the adaptive feedforward beside the calibration, published
  /// through feedforward(). Its model is published once here (the loop's starting model).
  void set_feedforward(FeedforwardAdaptation* feedforward);
  /// Loop side (reader: read_rt()). RT-safe. Holds a default model without set_feedforward.
  FeedforwardBuffer& feedforward() noexcept { return *feedforward_buffer_; }
  /// Each estimate as it is made (reader: one ordinary thread, the recorder's for the live
  /// view; never the loop).
  Estimates& estimates() noexcept { return *estimates_; }
  [[nodiscard]] std::uint64_t feedforward_published() const noexcept {
    return feedforward_published_.load(std::memory_order_acquire);
  }
  /// True once the feedforward's adaptation threw (it then stops: the loop keeps the last
  /// model published, the calibration goes on).
  [[nodiscard]] bool feedforward_failed() const noexcept {
    return feedforward_failed_.load(std::memory_order_acquire);
  }

  /// Test hook, set before start(): called in the thread before each record is consumed.
  void set_hook(std::function<void(const rt::CycleRecord&)> hook) { hook_ = std::move(hook); }

  /// Starts the thread once; later calls (also after stop()) do nothing.
  void start();
  /// Finishes the records already in the ring, then joins.
  void stop();
  [[nodiscard]] bool running() const noexcept { return running_.load(std::memory_order_acquire); }

  /// Records consumed so far (acquire: everything the thread did for them is visible).
  [[nodiscard]] std::uint64_t consumed() const noexcept {
    return consumed_.load(std::memory_order_acquire);
  }
  [[nodiscard]] std::uint64_t published() const noexcept {
    return published_.load(std::memory_order_acquire);
  }

 private:
  void run();

  Adaptation& adaptation_;
  int nice_;
  std::unique_ptr<Ring> ring_;
  std::unique_ptr<Parameters> parameters_;
  FeedforwardAdaptation* feedforward_ = nullptr;
  std::unique_ptr<FeedforwardBuffer> feedforward_buffer_;
  std::unique_ptr<Estimates> estimates_;
  std::atomic<std::uint64_t> feedforward_published_{0};
  std::atomic<bool> feedforward_failed_{false};
  std::function<void(const rt::CycleRecord&)> hook_;
  std::atomic<bool> running_{false};
  bool started_ = false;
  std::atomic<std::uint64_t> consumed_{0};
  std::atomic<std::uint64_t> published_{0};
  std::thread thread_;
};

}  // namespace linetrack::adapt
