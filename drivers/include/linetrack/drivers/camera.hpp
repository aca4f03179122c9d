#pragma once
/// @file
/// The camera as the loop sees it: the newest complete Mono8 frame with the stamp of the trigger
/// that exposed it, read row by row.

#include <chrono>
#include <cstdint>
#include <span>

#include "linetrack/drivers/robot_interface.hpp"

namespace linetrack::drivers {

struct FrameInfo {
  std::uint64_t frame_id = 0;
  /// Trigger instant on CLOCK_MONOTONIC: the controller's nominal exposure time.
  std::chrono::nanoseconds trigger_stamp{0};
  int width = 0;
  int height = 0;
};

class Camera {
 public:
  virtual ~Camera() = default;
  /// Makes the newest complete frame not yet taken the current one. kNoData when there is none.
  /// RT-safe; never blocks.
  virtual DriverStatus try_take_frame_rt(FrameInfo& info) noexcept = 0;
  /// Pixels of one row of the current frame; empty when @p row is outside the image. RT-safe.
  virtual std::span<const std::uint8_t> row_rt(int row) noexcept = 0;
};

}  // namespace linetrack::drivers
