#pragma once
/// @file
/// The simulated cell's camera as a GigE Vision device: Aravis' fake camera
/// (`ArvGvFakeCamera`) on 127.0.0.1 whose fill callback renders the cell's frame of the tick it
/// was triggered in, so that the loop reads, through the real Aravis driver, frames that crossed
/// GVCP and GVSP. Optional packet loss (`gvsp-lost-ratio`) damages frames on the way.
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
};

struct GigeSimCameraStats {
  std::uint64_t frames = 0;  ///< rendered and sent
  std::uint64_t blank = 0;   ///< sent without the cell's image (its exposure never came)
  /// When the triggers reached the camera after their slot's trigger instant (the software
  /// trigger's way through the host and GVCP): truth for the evaluation, over the rendered frames.
  std::chrono::nanoseconds trigger_delay_mean{0};
  std::chrono::nanoseconds trigger_delay_max{0};
};

class GigeSimCamera {
 public:
  /// Enables @p cell's exposure feed; serves until destroyed. Throws std::runtime_error when a
  /// network interface other than loopback is up, or the fake camera cannot start.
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
