#pragma once
/// @file
/// A V4L2 capture device (Video4Linux2, kernel API): Mono8 (GREY) or YUYV (its Y bytes taken:
/// the cheap conversion), size and DV timings negotiated at set-up with an error that lists what
/// the device offers, mmap streaming with every buffer allocated at start-up, controls from
/// config, a capture thread that checks each buffer (error flag, size, sequence gaps, the
/// camera's embedded frame counter) and copies the newest good frame into a triple buffer the
/// loop takes from without waiting.
///
/// Time: the frame's exposure start comes from the camera: its embedded exposure stamp
/// (embedded_info.hpp, the camera's clock taken as CLOCK_MONOTONIC: a camera synchronised to the
/// host) when configured, else the buffer's stamp, which must be V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC
/// (already our clock; others are counted as unstamped and get the dequeue time): the start of
/// the exposure (V4L2_BUF_FLAG_TSTAMP_SRC_SOE) or its end (EOF, the default: minus readout and
/// exposure). It is the frame's device_mono. Which trigger exposed it is decided by that stamp
/// alone: on the grid the driver was started on (a frame is used only when its stamp minus
/// stamp_delay lies within max_stamp_error of one trigger instant, else counted stamp_rejected),
/// or, with tie_to_grid false, by the loop's pulses (PulseTiedCamera, drivers/trigger).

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
  /// Frames carry the camera's embedded image information (frame counter, exposure stamp).
  bool embedded_info = false;
  std::chrono::nanoseconds readout{0};
  std::chrono::nanoseconds trigger_offset{0};
  /// The tie on the grid (camera.max_stamp_error_s, camera.stamp_delay_s).
  bool tie_to_grid = true;
  std::chrono::nanoseconds max_stamp_error{std::chrono::milliseconds(2)};
  std::chrono::nanoseconds stamp_delay{0};
};

class V4l2Camera final : public Camera {
 public:
  /// Opens and configures the device, maps every buffer. Throws CameraError naming the device
  /// and the setting.
  explicit V4l2Camera(const V4l2CameraConfig& config);
  ~V4l2Camera() override;
  V4l2Camera(const V4l2Camera&) = delete;
  V4l2Camera& operator=(const V4l2Camera&) = delete;

  /// Starts streaming; a frame is tied to the trigger at @p epoch + k x @p period + offset its
  /// stamp names (unless tie_to_grid is off).
  void start(std::chrono::nanoseconds epoch, std::chrono::nanoseconds period);
  /// Re-bases the trigger grid on slot 0 at @p epoch: the loop's executive started on a later
  /// slot than planned (a late thread start). An atomic store: RT-safe.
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
