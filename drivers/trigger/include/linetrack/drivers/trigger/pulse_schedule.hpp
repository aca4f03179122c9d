#pragma once
/// @file
/// Which slots a trigger fires for, and when: every n-th slot of the loop's grid (slots 0, n,
/// 2n, ...: camera.every_cycles), at the slot's start plus the trigger offset. The grid is the
/// loop's own clock or the robot's (CycleGrid): following the robot's, the pulses keep their
/// phase to its joint samples. One thread; the hardware trigger's pulse thread and the simulated
/// trigger both plan by it.

#include <algorithm>
#include <chrono>
#include <cstdint>

#include "linetrack/drivers/cycle_grid.hpp"

namespace linetrack::drivers {

class PulseSchedule {
 public:
  void start(const CycleGrid& grid, std::int64_t every, std::chrono::nanoseconds offset) noexcept {
    grid_ = grid;
    every_ = std::max<std::int64_t>(every, 1);
    offset_ = offset;
    next_ = 0;
  }
  /// The grid from here on (the master's newest estimate); the slots do not change.
  void follow(const CycleGrid& grid) noexcept { grid_ = grid; }
  [[nodiscard]] std::int64_t next_slot() const noexcept { return next_; }
  [[nodiscard]] std::int64_t every() const noexcept { return every_; }
  /// The instant of the next pulse on the current grid.
  [[nodiscard]] std::chrono::nanoseconds next_planned() const noexcept {
    return grid_.at(next_) + offset_;
  }
  /// The pulse interval (every x period).
  [[nodiscard]] std::chrono::nanoseconds interval() const noexcept { return every_ * grid_.period; }
  /// The next pulse was fired: the one after is a pulse interval later.
  void fired() noexcept { next_ += every_; }
  /// After a stall: on to the first slot of the schedule whose instant has not passed at
  /// @p now (the grid stays; the slots in between are never fired late).
  void skip_begun(std::chrono::nanoseconds now) noexcept {
    const std::int64_t s = grid_.first_slot_from(now, offset_);
    if (s > next_) {
      next_ = (s + every_ - 1) / every_ * every_;
    }
  }

 private:
  CycleGrid grid_;
  std::int64_t every_ = 1;
  std::chrono::nanoseconds offset_{0};
  std::int64_t next_ = 0;
};

}  // namespace linetrack::drivers
