#pragma once
/// @file
/// The simulated cell's camera written into a V4L2 output device (vivid's video loopback in the
/// emulated target): at every trigger instant of the loop's grid the cell's frame exposed then
/// is rendered, tagged with its trigger count (frame_tag.hpp) and queued on the output; the
/// capture node delivers whatever output frame is current when it captures, so frames can
/// repeat or be skipped, which the capture driver sees by the tag.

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
  /// Fault injection: the frames of these ticks are never written (sorted).
  std::vector<std::int64_t> skip_ticks;
};

struct V4l2SimOutputStats {
  std::uint64_t frames = 0;     ///< rendered and queued
  std::uint64_t late = 0;       ///< slots skipped because the writer was late
  std::uint64_t no_buffer = 0;  ///< slots skipped because every output buffer was queued
  std::uint64_t blank = 0;      ///< the cell's poses did not come in time
  std::uint64_t skipped = 0;    ///< left out on purpose (skip_ticks)
};

class V4l2SimOutput {
 public:
  /// Configures the output like the capture side (GREY, the cell's image size, DV timings) and
  /// maps its buffers; enables the cell's exposure feed. Throws CameraError naming the device.
  V4l2SimOutput(SimCell& cell, const V4l2SimOutputConfig& config);
  ~V4l2SimOutput();
  V4l2SimOutput(const V4l2SimOutput&) = delete;
  V4l2SimOutput& operator=(const V4l2SimOutput&) = delete;

  /// Starts streaming and the writer thread (it waits for the cell's epoch, then writes on the
  /// grid epoch + k x period + offset).
  void start();
  void stop();
  [[nodiscard]] V4l2SimOutputStats stats() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace linetrack::drivers::sim
