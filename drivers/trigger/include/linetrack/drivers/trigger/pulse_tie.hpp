#pragma once
/// @file
/// Ties a frame to the trigger pulse that exposed it, by the camera's own stamp: a frame is used
/// only if exactly one pulse, not yet tied to another frame, lies within `max_error` of the
/// camera's exposure stamp minus `stamp_delay`; the frame then gets that pulse's exposure instant
/// (its strobe edge when wired, else the pulse plus the configured delay) as its trigger stamp.
/// Every other frame is not used, and counted by why (the plausibility gate of
/// camera.max_stamp_error_s for every camera and trigger source).
///
/// Why a used frame belongs to its own pulse: pulses are at least half a period apart (late ones
/// are skipped by the trigger), the window is at most a quarter period each way, so no window
/// holds two pulses, and a camera stamp more than a quarter period from its pulse is refused.
/// What it cannot see: a camera clock off by a whole number of periods (the served frames' truth
/// tag shows that; `sim.v4l2.stamp_shift_slots` injects it).
///
/// PulseTiedCamera is the loop's camera with the tie in front: each take first drains the
/// trigger's completed pulses, then ties the newest frame. One thread (the loop's); RT-safe:
/// fixed capacity, no allocation, no locks.

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>

#include "linetrack/drivers/camera.hpp"
#include "linetrack/drivers/trigger/trigger.hpp"

namespace linetrack::drivers {

struct PulseTieConfig {
  std::chrono::nanoseconds max_error{std::chrono::milliseconds(2)};
  /// The camera's stamp minus this is the pulse's exposure instant (a constant of the camera).
  std::chrono::nanoseconds stamp_delay{0};
};

struct PulseTieStats {
  std::uint64_t pulses = 0;       ///< pulses added
  std::uint64_t tied = 0;         ///< frames tied to a pulse (handed on)
  std::uint64_t unstamped = 0;    ///< frames without a camera stamp: cannot be tied
  std::uint64_t no_pulse = 0;     ///< no pulse within the window (or it was never fired)
  std::uint64_t ambiguous = 0;    ///< more than one pulse within the window
  std::uint64_t pulse_taken = 0;  ///< the pulse in the window was tied to an earlier frame
  std::int64_t max_error_ns = 0;  ///< largest |stamp - delay - pulse exposure| of a tied frame
  std::int64_t sum_error_ns = 0;  ///< their sum (with `tied`: the mean)
  /// Frames not used, all reasons.
  [[nodiscard]] std::uint64_t rejected() const noexcept {
    return unstamped + no_pulse + ambiguous + pulse_taken;
  }
};

class PulseTie {
 public:
  static constexpr std::size_t kCapacity = 32;  ///< pulses kept (the newest)

  explicit PulseTie(const PulseTieConfig& config) noexcept : config_(config) {}
  void reset() noexcept;
  void add_pulse_rt(const TriggerEvent& event) noexcept;
  /// Ties @p info by its device_mono (the camera's exposure stamp on CLOCK_MONOTONIC): sets
  /// trigger_stamp to the pulse's exposure instant. False (info untouched): not used.
  bool tie_rt(FrameInfo& info) noexcept;
  /// The tick of the pulse the last successful tie_rt used.
  [[nodiscard]] std::int64_t last_tick() const noexcept { return last_tick_; }
  [[nodiscard]] const PulseTieStats& stats() const noexcept { return stats_; }

 private:
  struct Entry {
    TriggerEvent event;
    bool used = false;
  };
  PulseTieConfig config_;
  std::array<Entry, kCapacity> ring_{};
  std::size_t head_ = 0;  // next write
  std::size_t count_ = 0;
  std::int64_t last_tick_ = -1;
  PulseTieStats stats_;
};

class PulseTiedCamera final : public Camera {
 public:
  static constexpr std::size_t kObserved = 64;

  PulseTiedCamera(Camera& inner, const PulseTieConfig& config) noexcept
      : inner_(inner), tie_(config) {}
  /// The trigger whose pulses expose the camera; null: none (every frame is refused). Set up
  /// before the loop runs.
  void set_trigger(Trigger* trigger) noexcept { trigger_ = trigger; }
  /// Takes the trigger's completed pulses into the tie (and into the observer queue that
  /// try_take_pulse_rt reads). try_take_frame_rt does this first. RT-safe.
  void poll_trigger_rt() noexcept;
  DriverStatus try_take_frame_rt(FrameInfo& info) noexcept override;
  std::span<const std::uint8_t> row_rt(int row) noexcept override { return inner_.row_rt(row); }
  std::span<const std::uint8_t> row_part_rt(int row, int begin, int end) noexcept override {
    return inner_.row_part_rt(row, begin, end);
  }
  /// The pulses taken, oldest first, for a report (trigger-test); those not read within
  /// kObserved are dropped. RT-safe.
  DriverStatus try_take_pulse_rt(TriggerEvent& event) noexcept;
  [[nodiscard]] const PulseTieStats& stats() const noexcept { return tie_.stats(); }
  void reset() noexcept;

 private:
  Camera& inner_;
  Trigger* trigger_ = nullptr;
  PulseTie tie_;
  std::array<TriggerEvent, kObserved> observed_{};
  std::size_t observed_head_ = 0;
  std::size_t observed_count_ = 0;
};

}  // namespace linetrack::drivers
