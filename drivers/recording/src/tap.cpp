#include "linetrack/drivers/tap.hpp"

#include <algorithm>
#include <cstring>

namespace linetrack::drivers {

DriverStatus RobotTap::read_joints_rt(JointSample& sample) noexcept {
  const DriverStatus s = inner_.read_joints_rt(sample);
  io_.joints_read = true;
  io_.joints_status = s;
  io_.joints = sample;
  return s;
}

DriverStatus RobotTap::send_setpoint_rt(const JointSetpoint& setpoint) noexcept {
  const DriverStatus s = inner_.send_setpoint_rt(setpoint);
  io_.setpoint_sent = true;
  io_.setpoint_status = s;
  io_.setpoint = setpoint;
  return s;
}

DriverStatus CameraTap::try_take_frame_rt(FrameInfo& info) noexcept {
  const DriverStatus s = inner_.try_take_frame_rt(info);
  io_.frame_taken = true;
  io_.frame.status = s;
  io_.frame.rows_read = 0;
  io_.frame.rows_not_noted = 0;
  buffered_ = false;
  if (s != DriverStatus::kOk) {
    return s;
  }
  if (info.trigger_tick >= 0) {
    info.trigger_tick -= trigger_tick_base_;  // the trigger's slot -> the loop's tick
  }
  io_.frame.info = info;
  width_ = info.width;
  height_ = info.height;
  buffered_ =
      width_ > 0 && height_ > 0 &&
      static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_) <= buffer_.size();
  if (buffered_ && (full_frame_ || view_stride_ > 0)) {
    const int step = full_frame_ ? 1 : view_stride_;
    for (int r = 0; r < height_; r += step) {
      copy_row_rt(r, inner_.row_rt(r));
    }
  }
  return s;
}

std::span<const std::uint8_t> CameraTap::row_rt(int row) noexcept {
  const std::span<const std::uint8_t> pixels = inner_.row_rt(row);
  note_row_rt(row);
  if (buffered_ && !full_frame_) {
    copy_row_rt(row, pixels);
  }
  return pixels;
}

std::span<const std::uint8_t> CameraTap::row_part_rt(int row, int begin, int end) noexcept {
  if (buffered_) {
    return row_rt(row);
  }
  note_row_rt(row);
  return inner_.row_part_rt(row, begin, end);
}

void CameraTap::note_row_rt(int row) noexcept {
  if (io_.frame.rows_read < kMaxRowsRead) {
    io_.frame.rows[io_.frame.rows_read++] = static_cast<std::int16_t>(std::clamp(row, -1, 32767));
  } else {
    ++io_.frame.rows_not_noted;
  }
}

void CameraTap::copy_row_rt(int row, std::span<const std::uint8_t> pixels) noexcept {
  if (row < 0 || row >= height_ || pixels.size() != static_cast<std::size_t>(width_)) {
    return;
  }
  std::memcpy(buffer_.data() + static_cast<std::size_t>(row) * static_cast<std::size_t>(width_),
              pixels.data(), pixels.size());
}

}  // namespace linetrack::drivers
