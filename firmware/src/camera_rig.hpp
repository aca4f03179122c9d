#pragma once
// The loop's camera when it is not the simulated cell's own (camera.driver aravis or v4l2), with
// the cell served through the real stack when configured (sim.gige, sim.v4l2). Used by the run
// (SimSession) and by trigger-test.
#include <chrono>
#include <memory>

#include "linetrack/drivers/camera/aravis_camera.hpp"
#include "linetrack/drivers/camera/v4l2_camera.hpp"
#include "linetrack/drivers/sim/gige_sim_camera.hpp"
#include "linetrack/drivers/sim/v4l2_sim_output.hpp"
#include "linetrack/drivers/trigger/pulse_tie.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {

/// The loop's camera when it is not the cell's own: a GigE Vision camera through Aravis, and
/// (with sim.gige.serve) the cell itself served as Aravis' fake camera on loopback.
struct CameraRig {
  std::unique_ptr<drivers::sim::GigeSimCamera> server;
  std::unique_ptr<drivers::AravisCamera> aravis;
  std::unique_ptr<drivers::sim::V4l2SimOutput> v4l2_output;
  std::unique_ptr<drivers::V4l2Camera> v4l2;
  /// camera.triggered: the driver's frames tied by the loop's trigger pulses (the loop's camera).
  std::unique_ptr<drivers::PulseTiedCamera> tied;
  drivers::Camera* loop = nullptr;

  /// The driver's counters and what it negotiated; with the pulse tie, the frames it did not use
  /// count as stamp_rejected and its errors are the stamp errors (the loop thread, or after stop).
  [[nodiscard]] drivers::CameraStats stats() const noexcept {
    drivers::CameraStats s = aravis ? aravis->stats() : v4l2->stats();
    if (tied) {
      const drivers::PulseTieStats& t = tied->stats();
      s.stamp_rejected += t.rejected();
      s.max_stamp_error_ns = t.max_error_ns;
      s.sum_stamp_error_ns = t.sum_error_ns;
    }
    return s;
  }
  /// Starts the served cell (if any) and the driver on the grid epoch + k x period.
  void start(std::chrono::nanoseconds epoch, std::chrono::nanoseconds period) {
    if (tied) {
      tied->reset();
    }
    if (v4l2_output) {
      v4l2_output->start();
    }
    if (aravis) {
      aravis->start(epoch, period);
    }
    if (v4l2) {
      v4l2->start(epoch, period);
    }
  }
  /// The loop's actual slot 0 (its first cycle): the V4L2 counter's grid follows it (the
  /// cell's writer counts from the cell's epoch, which the first cycle sets). RT-safe.
  void set_epoch_rt(std::chrono::nanoseconds epoch) noexcept {
    if (v4l2) {
      v4l2->set_epoch_rt(epoch);
    }
  }
  void stop() {
    if (aravis) {
      aravis->stop();
    }
    if (v4l2) {
      v4l2->stop();
    }
    if (v4l2_output) {
      v4l2_output->stop();
    }
  }
};

/// Null for camera.driver: sim. Throws CameraError (or std::runtime_error for a served GigE
/// camera outside a private network namespace) at set-up.
std::unique_ptr<CameraRig> make_camera_rig(const AppConfig& c, drivers::sim::SimCell& cell);

}  // namespace linetrack::firmware
