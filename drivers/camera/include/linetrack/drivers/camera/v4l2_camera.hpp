#pragma once
/// @file
/// A V4L2 capture device (Video4Linux2, kernel API): Mono8 (GREY) or YUYV (its Y bytes taken:
/// the cheap conversion), size and DV timings negotiated at set-up with an error that lists what
/// the device offers, mmap streaming with every buffer allocated at start-up, controls from
/// config, a capture thread that checks each buffer (error flag, size, sequence gaps, the
/// embedded frame counter) and copies the newest good frame into a triple buffer the loop takes
/// from without waiting.
///
/// Time: buffers must carry V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC stamps (already our clock; others
/// are counted as unstamped and get the dequeue time). The stamp is the end of the frame
/// (V4L2_BUF_FLAG_TSTAMP_SRC_EOF, the default) or the start of the exposure (SOE); the exposure
/// centre is stamp + exposure/2 (SOE) or stamp - readout - exposure/2 (EOF). With an embedded
/// frame counter (frame_tag.hpp) the frame belongs to that trigger of the grid the driver was
/// started on; without one its exposure centre is its trigger stamp.

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "linetrack/drivers/camera.hpp"
#include "linetrack/drivers/camera/aravis_camera.hpp"  // CameraError

namespace linetrack::drivers {

struct V4l2CameraConfig {
  std::string device = "/dev/video0";
  int width = 640;
  int height = 480;
  std::string pixel_format = "GREY";  ///< "GREY" (Mono8) or "YUYV" (Y taken)
  std::size_t buffers = 4;
  /// SCHED_FIFO priority of the capture thread (0: leave it); below the loop's.
  int priority = 0;
  double frame_rate_hz = 50.0;  ///< picks the DV timings of a DV input (the loop's 1/T)
  double exposure_s = 0.001;
  bool set_exposure = true;  ///< V4L2_CID_EXPOSURE_ABSOLUTE; an error if the device lacks it
  double gain = -1.0;        ///< V4L2_CID_GAIN; < 0: leave as is
  /// Further controls (id, value) set at start-up, e.g. a device's own.
  std::vector<std::pair<std::uint32_t, std::int32_t>> controls;
  bool embedded_counter = false;  ///< frames carry the frame_tag.hpp counter
  std::chrono::nanoseconds readout{0};
  std::chrono::nanoseconds trigger_offset{0};
};

class V4l2Camera final : public Camera {
 public:
  /// Opens and configures the device, maps every buffer. Throws CameraError naming the device
  /// and the setting.
  explicit V4l2Camera(const V4l2CameraConfig& config);
  ~V4l2Camera() override;
  V4l2Camera(const V4l2Camera&) = delete;
  V4l2Camera& operator=(const V4l2Camera&) = delete;

  /// Starts streaming; frames with an embedded counter n belong to the trigger at
  /// @p epoch + n x @p period + offset.
  void start(std::chrono::nanoseconds epoch, std::chrono::nanoseconds period);
  /// Re-bases the counter's grid on slot 0 at @p epoch: the loop's executive started on a later
  /// slot of the grid than planned (a late thread start), and the writer's counter counts from
  /// there. An atomic store: RT-safe.
  void set_epoch_rt(std::chrono::nanoseconds epoch) noexcept;
  void stop();

  DriverStatus try_take_frame_rt(FrameInfo& info) noexcept override;
  std::span<const std::uint8_t> row_rt(int row) noexcept override;

  [[nodiscard]] CameraStats stats() const noexcept;
  /// What was negotiated, for the log: format, size, stride, timings, timestamp source.
  [[nodiscard]] std::string description() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The fourcc as four characters ("GREY").
std::string fourcc_name(std::uint32_t fourcc);

}  // namespace linetrack::drivers
