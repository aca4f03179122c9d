#pragma once
/// @file
/// The simulated cell's camera as a GigE Vision device: Aravis' fake camera
/// (`ArvGvFakeCamera`) on 127.0.0.1 whose fill callback renders the cell's frame of the tick it
/// was triggered in, so that the loop reads, through the real Aravis driver, frames that crossed
/// GVCP and GVSP. Optional packet loss (`gvsp-lost-ratio`) damages frames on the way.
///
/// Triggered by a wire (gpio_sim_dir set): the camera's trigger input is a gpio-sim line the
/// loop's GPIO trigger drives, as a real camera's Line1 is wired to it. Its GenICam then offers
/// TriggerSource Line1 instead of Software (the fake camera knows a software trigger only: the
/// same register, so a controller configures the line as on a rig). The input thread exposes
/// strobe_delay after each rising level it sees, drives strobe_line high at that instant and
/// queues the exposure; the fake camera's thread reads it out (the fill, once the arm's poses of
/// that instant exist) with the exposure's stamp. No grid of its own: without an edge there is
/// no frame.
///
/// Every process that creates one must run in a private network namespace with loopback alone
/// (`unshare -n`): the constructor refuses when any other interface is up.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

#include "linetrack/drivers/sim/sim_cell.hpp"

namespace linetrack::drivers::sim {

struct GigeSimCameraConfig {
  std::string serial = "LT-SIM";
  double lost_ratio = 0.0;  ///< share of GVSP packets the camera never sends
  /// The trigger's offset from the loop's slot start (the software trigger's grid).
  std::chrono::nanoseconds trigger_offset{0};
  /// SCHED_FIFO priority of the fake camera's thread (0: leave it). A real camera has its own
  /// processor; the emulated one shares the host's, so it gets a priority (below the loop's)
  /// that keeps ordinary load from delaying its exposures.
  int priority = 0;
  /// The trigger input: the gpio-sim chip's sysfs directory; empty: the software trigger (GVCP).
  std::string gpio_sim_dir;
  int trigger_line = 0;
  int strobe_line = -1;  ///< the camera's strobe output wired to this line (-1: none)
  /// The camera exposes (and strobes) this long after the edge (its input's delay).
  std::chrono::nanoseconds strobe_delay{std::chrono::milliseconds(2)};
  std::chrono::nanoseconds strobe_width{std::chrono::milliseconds(5)};
};

struct GigeSimCameraStats {
  std::uint64_t frames = 0;    ///< rendered and sent
  std::uint64_t blank = 0;     ///< sent without the cell's image (its exposure never came)
  std::uint64_t triggers = 0;  ///< rising edges seen on the trigger input (wired)
  std::uint64_t strobes = 0;   ///< strobe edges driven
  /// Wired: exposures dropped because the readout was two behind (the fake camera's thread
  /// busy, or the controller had not set TriggerMode On with the line): no frame for them.
  std::uint64_t missed = 0;
  /// When the triggers reached the camera after their slot's trigger instant (the software
  /// trigger's way through the host and GVCP): truth for the evaluation, over the rendered frames.
  std::chrono::nanoseconds trigger_delay_mean{0};
  std::chrono::nanoseconds trigger_delay_max{0};
  /// Wired: from the exposure to its readout (the fill's start; the arm's poses of the exposure
  /// come with the loop's next cycle), over the rendered frames.
  std::chrono::nanoseconds readout_delay_mean{0};
  std::chrono::nanoseconds readout_delay_max{0};
};

class GigeSimCamera {
 public:
  /// Enables @p cell's exposure feed; serves until destroyed (wired: the input thread starts
  /// here and waits for the cell's epoch). Throws std::runtime_error when a network interface
  /// other than loopback is up or the fake camera cannot start, CameraError when the trigger
  /// input or strobe output cannot be opened.
  GigeSimCamera(SimCell& cell, const GigeSimCameraConfig& config);
  ~GigeSimCamera();
  GigeSimCamera(const GigeSimCamera&) = delete;
  GigeSimCamera& operator=(const GigeSimCamera&) = delete;

  /// The address a controller opens it by.
  [[nodiscard]] static const char* address() noexcept { return "127.0.0.1"; }
  [[nodiscard]] GigeSimCameraStats stats() const noexcept;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

/// Names of the network interfaces that are up, other than loopback (empty inside `unshare -n`
/// after `ip link set lo up`).
std::string non_loopback_interfaces_up();

}  // namespace linetrack::drivers::sim
