#include "linetrack/drivers/replay.hpp"

#include <algorithm>
#include <cstring>

namespace linetrack::drivers {

DriverStatus ReplayRobot::read_joints_rt(JointSample& sample) noexcept {
  if (!io_.joints_read) {
    return DriverStatus::kNoData;
  }
  sample = io_.joints;
  return io_.joints_status;
}

DriverStatus ReplayRobot::send_setpoint_rt(const JointSetpoint& setpoint) noexcept {
  sent_setpoint_ = setpoint;
  sent_ = true;
  return io_.setpoint_sent ? io_.setpoint_status : DriverStatus::kOk;
}

ReplayCamera::ReplayCamera() : have_row_(static_cast<std::size_t>(kMaxHeight)) {}

void ReplayCamera::set_next_rt(const FrameTake& take, std::span<const std::uint8_t> pixels,
                               bool full_frame) noexcept {
  // Only the rows the last take set are cleared: no pass over the whole table per cycle.
  for (std::size_t i = 0; i < take_.rows_read; ++i) {
    const int r = take_.rows[i];
    if (r >= 0 && r < kMaxHeight) {
      have_row_[static_cast<std::size_t>(r)] = 0;
    }
  }
  take_ = take;
  taken_ = false;
  full_frame_ = full_frame;
  no_pixels_ = false;
  pixels_ = {};
  if (take.status != DriverStatus::kOk) {
    take_.rows_read = 0;
    return;
  }
  const auto w = static_cast<std::size_t>(std::max(take.info.width, 0));
  const auto h = static_cast<std::size_t>(std::max(take.info.height, 0));
  if (h > static_cast<std::size_t>(kMaxHeight) || pixels.size() < w * h) {
    // No pixels (not recorded): the take is as recorded, every row read comes back empty and
    // is counted missing.
    take_.rows_read = 0;
    no_pixels_ = true;
    return;
  }
  pixels_ = pixels.first(w * h);
  for (std::size_t i = 0; i < take.rows_read; ++i) {
    const int r = take.rows[i];
    if (r >= 0 && static_cast<std::size_t>(r) < h) {
      have_row_[static_cast<std::size_t>(r)] = 1;
    }
  }
}

DriverStatus ReplayCamera::try_take_frame_rt(FrameInfo& info) noexcept {
  if (taken_ || take_.status != DriverStatus::kOk) {
    return taken_ ? DriverStatus::kNoData : take_.status;
  }
  taken_ = true;
  info = take_.info;
  return DriverStatus::kOk;
}

std::span<const std::uint8_t> ReplayCamera::row_rt(int row) noexcept {
  if (taken_ && no_pixels_) {
    ++rows_missing_;
    return {};
  }
  if (!taken_ || row < 0 || row >= take_.info.height) {
    return {};
  }
  if (!full_frame_ && have_row_[static_cast<std::size_t>(row)] == 0) {
    ++rows_missing_;
    return {};
  }
  const auto w = static_cast<std::size_t>(take_.info.width);
  return pixels_.subspan(static_cast<std::size_t>(row) * w, w);
}

}  // namespace linetrack::drivers
