#pragma once
/// @file
/// A GigE Vision (or USB3 Vision) camera through Aravis 0.8: Mono8, ROI, exposure and gain from
/// config, trigger on a hardware line or by software on the loop's grid, all stream buffers
/// allocated at start-up. Aravis' stream thread receives; an acquisition thread of ours pops
/// the buffers, checks them (status, frame ids with their 16-bit wrap, sequence) and copies the
/// newest complete frame into a triple buffer the loop takes from without ever waiting.
///
/// Time: the device's timestamp is the camera's clock (for the fake camera CLOCK_REALTIME at µs
/// resolution; neither monotonic nor ours). The host stamp (`arv_buffer_get_system_timestamp`,
/// CLOCK_REALTIME at the leader packet's arrival) is mapped into CLOCK_MONOTONIC by the two
/// clocks' offset read at the pop. The device clock is mapped by the smallest (host − device)
/// seen so far: the offset plus the least transfer delay; the frame's exposure instant on our
/// clock is device + that offset. With a software trigger the trigger instant (our clock, just
/// before the command) is the frame's trigger stamp; with a hardware line it is the mapped
/// device stamp unless a GPIO trigger provides the edge.
///
/// Every Aravis process must run in a private network namespace with loopback alone
/// (`unshare -n`): GigE Vision discovery broadcasts on every interface.

#include <chrono>
#include <cstdint>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>

#include "linetrack/drivers/camera.hpp"

namespace linetrack::drivers {

struct AravisCameraConfig {
  std::string device;  ///< name, serial or address (as arv_camera_new takes it)
  int width = 640;
  int height = 480;
  int offset_x = 0;
  int offset_y = 0;
  double exposure_s = 0.001;
  double gain = -1.0;                ///< < 0: leave as is
  std::string trigger = "Software";  ///< "Software", a line ("Line1", ...), or "Off" (free run)
  std::chrono::nanoseconds trigger_offset{0};
  /// SCHED_FIFO priority of the software-trigger thread (0: leave it; best effort).
  int trigger_priority = 0;
  int packet_size = 0;  ///< 0: negotiated (auto packet size)
  bool packet_resend = true;
  std::chrono::nanoseconds frame_timeout{std::chrono::milliseconds(200)};
  /// GigE Vision stream: an incomplete frame is given up this long after its last packet
  /// (Aravis' frame-retention; frames are delivered in order, so a damaged frame holds back the
  /// next ones until then). 0: Aravis' default (100 ms).
  std::chrono::nanoseconds frame_retention{0};
  /// GigE Vision stream: a missing packet is asked for again after this (packet-timeout).
  /// 0: Aravis' default (20 ms).
  std::chrono::nanoseconds packet_timeout{0};
  std::size_t buffers = 8;
};

/// Set-up failures naming the camera and the setting.
class CameraError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class AravisCamera final : public Camera {
 public:
  /// Opens and configures the camera, allocates every buffer. Throws CameraError.
  explicit AravisCamera(const AravisCameraConfig& config);
  ~AravisCamera() override;
  AravisCamera(const AravisCamera&) = delete;
  AravisCamera& operator=(const AravisCamera&) = delete;

  /// Starts acquisition; with a software trigger fires at @p epoch + k x @p period + offset.
  void start(std::chrono::nanoseconds epoch, std::chrono::nanoseconds period);
  void stop();

  DriverStatus try_take_frame_rt(FrameInfo& info) noexcept override;
  std::span<const std::uint8_t> row_rt(int row) noexcept override;

  /// Counters (any thread; a consistent snapshot is not guaranteed while running).
  [[nodiscard]] CameraStats stats() const noexcept;
  /// The device clock's offset to CLOCK_MONOTONIC as estimated so far (ns), and its spread
  /// (largest minus smallest host − device seen).
  [[nodiscard]] std::int64_t device_offset_ns() const noexcept;
  [[nodiscard]] std::int64_t device_offset_spread_ns() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace linetrack::drivers
