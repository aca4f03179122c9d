#pragma once
/// @file
/// A GigE Vision (or USB3 Vision) camera through Aravis 0.8: Mono8, ROI, exposure and gain from
/// config, trigger on a hardware line or by software on the loop's grid, all stream buffers
/// allocated at start-up. Aravis' stream thread receives; an acquisition thread of ours pops
/// the buffers, checks them (status, frame ids with their 16-bit wrap, sequence) and copies the
/// newest complete frame into a triple buffer the loop takes from without ever waiting.
///
/// Time: the device's timestamp is the camera's clock. The host stamp
/// (`arv_buffer_get_system_timestamp`, CLOCK_REALTIME at the leader packet's arrival) is mapped
/// into CLOCK_MONOTONIC by the two clocks' offset read at the pop. The device clock is mapped
/// by `clock`: kHost, the camera's clock is the host's CLOCK_REALTIME (a camera synchronised by
/// IEEE 1588 PTP with the host's clock disciplined by phc2sys, or Aravis' fake camera, which
/// stamps with the host's realtime clock), mapped exactly by the realtime - monotonic offset;
/// kFree, the camera's own unsynchronised clock, mapped by the smallest (host - device) seen so
/// far (the offset plus the least transfer delay).
///
/// The tie of a frame to the software trigger that exposed it: with kHost by the camera's stamp
/// alone. A frame is used only if exactly one trigger was fired at most `max_stamp_error`
/// before its stamp minus `stamp_delay` (and not after it, up to the clocks' tolerance of 2 us);
/// otherwise it is dropped and counted (`stamp_rejected`). A trigger is fired between 4 us and
/// half a period after its slot's instant and the window is at most a quarter period wide, so a
/// used frame was exposed in the slot of the trigger it is tied to: never in another. With kFree
/// the tie follows the block ids from one confirmed by arrival, and the camera's stamp checks it
/// relative to the best tie seen (a tie one trigger off moves the stamp by a period): a constant
/// error of the anchor cannot be seen there (use kHost, or a trigger line with a strobe). With a
/// hardware line the frame's trigger stamp is the mapped device stamp.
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

/// What the camera's timestamps count in (see the file comment).
enum class DeviceClock : std::uint8_t {
  kHost,  ///< the host's CLOCK_REALTIME (PTP-synchronised camera; Aravis' fake camera)
  kFree,  ///< the camera's own clock, offset unknown
};

struct AravisCameraConfig {
  std::string device;  ///< name, serial or address (as arv_camera_new takes it)
  /// The network interface the camera is wired to ("" any). Set, @c device must be the camera's
  /// IPv4 address: the camera is opened on that interface's address directly
  /// (arv_gv_device_new), without GigE Vision discovery, which broadcasts on every interface.
  std::string interface;
  int width = 640;
  int height = 480;
  int offset_x = 0;
  int offset_y = 0;
  double exposure_s = 0.001;
  double gain = -1.0;                ///< < 0: leave as is
  std::string trigger = "Software";  ///< "Software", a line ("Line1", ...), or "Off" (free run)
  std::chrono::nanoseconds trigger_offset{0};
  /// SCHED_FIFO priority of the software-trigger thread (0: leave it; best effort). It does
  /// GLib and GVCP work: keep it below the loop's.
  int trigger_priority = 0;
  /// SCHED_FIFO priority of Aravis' stream receive thread and of the acquisition thread that
  /// hands frames to the loop (0: leave them); below the loop's.
  int stream_priority = 0;
  DeviceClock clock = DeviceClock::kHost;
  /// A frame whose camera stamp minus stamp_delay lies more than this after its trigger (or
  /// before it) is not used (counted). At most a quarter of the period (set-up refuses more).
  std::chrono::nanoseconds max_stamp_error{std::chrono::milliseconds(2)};
  /// The camera's stamp minus the trigger instant for a trigger that is not delayed (the
  /// trigger's way to the camera plus where in the exposure the camera stamps).
  std::chrono::nanoseconds stamp_delay{0};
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

/// What a GigE Vision camera says about itself (its GenICam Device* features).
struct GigeIdentity {
  std::string vendor;
  std::string model;
  std::string serial;
  std::string local_address;  ///< the interface's address it was asked from
};

/// Opens the camera at IPv4 @p address from the address @p interface holds (unicast GVCP only,
/// no discovery), reads its identity and closes it. Throws CameraError saying why not (no such
/// interface, no address on it, no answer).
GigeIdentity identify_gige_camera(const std::string& address, const std::string& interface);

/// The IPv4 address @p interface holds (getifaddrs(3)); "" if none or no such interface.
std::string interface_ipv4_address(const std::string& interface);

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
