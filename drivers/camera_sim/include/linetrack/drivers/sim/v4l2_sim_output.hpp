#pragma once
/// @file
/// The simulated cell's camera written into a V4L2 output device (vivid's video loopback in the
/// emulated target). It behaves like a triggered industrial camera: it exposes when its trigger
/// comes, either a rising level on a gpio-sim line the loop's GPIO trigger drives (read through
/// the kernel's sysfs by an input thread, as a camera's trigger input sees the wire beside its
/// readout; answered with a strobe edge on another line when wired; the writer thread renders
/// and writes each exposure) or, without a line, on its own timer at the loop's grid (a camera in
/// timed mode). Each frame carries the camera's embedded image information (embedded_info.hpp:
/// its own exposure counter and stamp, nothing of the loop) and, for evaluation, the simulator's
/// truth tag (frame_tag.hpp: the slot whose trigger it answered). The capture node delivers
/// whatever output frame is current when it captures, so frames can repeat or be skipped, which
/// the capture driver sees by the counter.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "linetrack/drivers/sim/sim_cell.hpp"

namespace linetrack::drivers::sim {

struct V4l2SimOutputConfig {
  std::string device = "/dev/video1";
  double frame_rate_hz = 50.0;  ///< picks the DV timings (the loop's 1/T)
  std::size_t buffers = 4;
  /// SCHED_FIFO priority of the writer thread (0: leave it): the emulated camera shares the
  /// host's processor, a real one has its own.
  int priority = 0;
  std::chrono::nanoseconds trigger_offset{0};
  /// The trigger input: the gpio-sim chip's sysfs directory
  /// (/sys/devices/platform/<dev_name>/<chip_name>); empty: the camera's own timer.
  std::string gpio_sim_dir;
  int trigger_line = 0;
  int strobe_line = -1;  ///< the camera's strobe output wired to this line (-1: none)
  /// The exposure starts this long after the trigger edge; the strobe edge marks it.
  std::chrono::nanoseconds strobe_delay{0};
  std::chrono::nanoseconds strobe_width{std::chrono::milliseconds(5)};
  /// Fault injection: the frames of these ticks are never exposed (sorted).
  std::vector<std::int64_t> skip_ticks;
  /// Fault injection: the camera's exposure stamps are this many periods off (a camera clock
  /// wrong by whole periods, which no plausibility window can see; the truth tag does).
  std::int64_t stamp_shift_slots = 0;
};

struct V4l2SimOutputStats {
  std::uint64_t frames = 0;     ///< rendered and queued
  std::uint64_t late = 0;       ///< slots skipped because the writer was late
  std::uint64_t no_buffer = 0;  ///< slots skipped because every output buffer was queued
  std::uint64_t blank = 0;      ///< the cell's poses did not come in time
  std::uint64_t skipped = 0;    ///< left out on purpose (skip_ticks)
  std::uint64_t triggers = 0;   ///< trigger edges seen on the line (GPIO mode)
  std::uint64_t strobes = 0;    ///< strobe edges driven
};

class V4l2SimOutput {
 public:
  /// Configures the output like the capture side (GREY, the cell's image size, DV timings) and
  /// maps its buffers; enables the cell's exposure feed. Throws CameraError naming the device.
  V4l2SimOutput(SimCell& cell, const V4l2SimOutputConfig& config);
  ~V4l2SimOutput();
  V4l2SimOutput(const V4l2SimOutput&) = delete;
  V4l2SimOutput& operator=(const V4l2SimOutput&) = delete;

  /// Starts streaming and the writer thread (it waits for the cell's epoch, then exposes on
  /// each trigger edge, or on the grid epoch + k x period + offset). Throws CameraError naming
  /// the sysfs file when the trigger or strobe line cannot be opened.
  void start();
  void stop();
  [[nodiscard]] V4l2SimOutputStats stats() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace linetrack::drivers::sim
