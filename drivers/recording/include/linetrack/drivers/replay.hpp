#pragma once
/// @file
/// Replay drivers: the robot interface and the camera answering each cycle with what a
/// recording says the real drivers answered (drivers/tap.hpp). The replay session sets the
/// inputs of the next cycle before each step; the drivers keep what the cycle sent, for the
/// comparison with the recording. RT-safe (no allocation after construction).

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "linetrack/drivers/tap.hpp"

namespace linetrack::drivers {

class ReplayRobot final : public RobotInterface {
 public:
  /// The recorded I/O of the next cycle. RT-safe.
  void set_next_rt(const CycleIo& io) noexcept {
    io_ = io;
    sent_ = false;
  }
  DriverStatus read_joints_rt(JointSample& sample) noexcept override;
  DriverStatus send_setpoint_rt(const JointSetpoint& setpoint) noexcept override;
  /// What the cycle sent this step (valid if sent()).
  [[nodiscard]] const JointSetpoint& sent_setpoint() const noexcept { return sent_setpoint_; }
  [[nodiscard]] bool sent() const noexcept { return sent_; }

 private:
  CycleIo io_;
  JointSetpoint sent_setpoint_;
  bool sent_ = false;
};

class ReplayCamera final : public Camera {
 public:
  /// Frames up to kMaxHeight rows (the recording reader refuses larger ones).
  static constexpr int kMaxHeight = 16384;
  ReplayCamera();
  /// The recorded take of the next cycle, with its pixels (width x height; rows not recorded
  /// are missing unless @p full_frame). The pixels are not copied: @p pixels must stay valid
  /// until the next call. RT-safe.
  void set_next_rt(const FrameTake& take, std::span<const std::uint8_t> pixels,
                   bool full_frame) noexcept;
  DriverStatus try_take_frame_rt(FrameInfo& info) noexcept override;
  std::span<const std::uint8_t> row_rt(int row) noexcept override;
  /// Rows the cycle asked for that the recording does not hold (a what-if reading other rows,
  /// or any row of a frame whose pixels were not recorded).
  [[nodiscard]] std::uint64_t rows_missing() const noexcept { return rows_missing_; }

 private:
  FrameTake take_;
  bool taken_ = false;
  bool full_frame_ = false;
  bool no_pixels_ = false;  ///< the take's pixels were not recorded: every row read is missing
  std::span<const std::uint8_t> pixels_;
  std::vector<std::uint8_t> have_row_;  // kMaxHeight; only the rows of take_ are set
  std::uint64_t rows_missing_ = 0;
};

}  // namespace linetrack::drivers
