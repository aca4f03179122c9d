#pragma once
/// @file
/// Recording taps: decorators of the robot interface and the camera that forward every call to
/// the real driver and note, in a plain CycleIo, what the loop read and sent. The recorder
/// (firmware/) copies CycleIo after each cycle into its ring; the camera tap copies the rows
/// the loop read (or the whole frame) into a frame buffer the recorder lends it. Everything is
/// RT-safe: fixed-size members, memcpy, no allocation.

#include <array>
#include <cstdint>
#include <span>

#include "linetrack/drivers/camera.hpp"
#include "linetrack/drivers/robot_interface.hpp"

namespace linetrack::drivers {

/// Rows the loop may read of one frame: per look-ahead row (control::kMaxLookahead + 1 = 64) the
/// two image rows it lies between, each once more over the widened window where the first read
/// failed: 4 x 64 (firmware/src/sim_session.cpp asserts it). Reads beyond are counted, not noted,
/// and replay then lacks those rows: at 192 a slow pass over the shipped line's cover (most rows
/// retried) did not replay bit-exact.
inline constexpr std::size_t kMaxRowsRead = 256;

/// The camera's answer to the cycle's take, and the rows the cycle then read, in call order.
struct FrameTake {
  DriverStatus status = DriverStatus::kNoData;
  FrameInfo info;
  std::uint16_t rows_read = 0;
  std::uint16_t rows_not_noted = 0;  ///< reads beyond kMaxRowsRead
  std::array<std::int16_t, kMaxRowsRead> rows{};
};

/// Everything one cycle read from and sent to its drivers.
struct CycleIo {
  bool joints_read = false;
  DriverStatus joints_status = DriverStatus::kNoData;
  JointSample joints;
  bool setpoint_sent = false;
  DriverStatus setpoint_status = DriverStatus::kNoData;
  JointSetpoint setpoint;
  bool frame_taken = false;  ///< try_take_frame_rt was called
  FrameTake frame;
};

class RobotTap final : public RobotInterface {
 public:
  RobotTap(RobotInterface& inner, CycleIo& io) noexcept : inner_(inner), io_(io) {}
  DriverStatus read_joints_rt(JointSample& sample) noexcept override;
  DriverStatus send_setpoint_rt(const JointSetpoint& setpoint) noexcept override;

 private:
  RobotInterface& inner_;
  CycleIo& io_;
};

class CameraTap final : public Camera {
 public:
  CameraTap(Camera& inner, CycleIo& io) noexcept : inner_(inner), io_(io) {}
  /// Where the pixels of the next frame taken go (width x height bytes; empty: nowhere), and
  /// whether the whole frame is copied at the take or only the rows the loop reads; with
  /// @p view_stride above 0 also every view_stride-th row at the take (the live view's image:
  /// on the simulated cell each such row is rendered here, in the loop's thread). RT-safe.
  void set_frame_buffer_rt(std::span<std::uint8_t> buffer, bool full_frame,
                           int view_stride = 0) noexcept {
    buffer_ = buffer;
    full_frame_ = full_frame;
    view_stride_ = view_stride;
  }
  /// Whether the current frame's pixels went to the buffer (it was large enough). RT-safe.
  [[nodiscard]] bool frame_buffered() const noexcept { return buffered_; }
  /// The trigger's slot of the loop's tick 0: a frame's FrameInfo::trigger_tick is handed on
  /// (and recorded) as the loop's tick of its pulse. RT-safe.
  void set_trigger_tick_base_rt(std::int64_t base) noexcept { trigger_tick_base_ = base; }
  DriverStatus try_take_frame_rt(FrameInfo& info) noexcept override;
  std::span<const std::uint8_t> row_rt(int row) noexcept override;
  /// A window only when the pixels are not recorded: a recorded row is the whole row.
  std::span<const std::uint8_t> row_part_rt(int row, int begin, int end) noexcept override;

 private:
  void note_row_rt(int row) noexcept;
  void copy_row_rt(int row, std::span<const std::uint8_t> pixels) noexcept;
  Camera& inner_;
  CycleIo& io_;
  std::span<std::uint8_t> buffer_;
  bool full_frame_ = false;
  int view_stride_ = 0;
  bool buffered_ = false;
  std::int64_t trigger_tick_base_ = 0;
  int width_ = 0;
  int height_ = 0;
};

}  // namespace linetrack::drivers
