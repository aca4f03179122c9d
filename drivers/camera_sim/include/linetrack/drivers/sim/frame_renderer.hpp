#pragma once
/// @file
/// Whole frames of the simulated cell for a camera outside the loop (the fake GigE Vision
/// camera, the V4L2 output). The camera exposes when its trigger reaches it: at that instant on
/// CLOCK_MONOTONIC plus the true time offset (sim.truth.time_offset_s), so the transfer of a
/// software trigger (GVCP) is part of the offset the controller must calibrate, as on a real
/// rig. The cell publishes where its true camera was; the renderer, in the camera's thread,
/// waits until the arm has moved past the exposure and renders every row with the cell's
/// renderer settings and seed (the noise keyed by the tick the trigger came in).

#include <chrono>
#include <cstdint>
#include <span>

#include "linetrack/drivers/camera/frame_tag.hpp"
#include "linetrack/drivers/sim/line_curve.hpp"
#include "linetrack/drivers/sim/line_renderer.hpp"
#include "linetrack/drivers/sim/sim_cell.hpp"

namespace linetrack::drivers::sim {

class FrameRenderer {
 public:
  /// @p cell must have its exposure feed enabled and outlive the renderer.
  explicit FrameRenderer(SimCell& cell);

  /// The tick whose slot @p now (CLOCK_MONOTONIC) falls in, trigger offset @p offset
  /// subtracted, on the cell's stamp epoch. Camera thread.
  [[nodiscard]] std::int64_t tick_at(std::chrono::nanoseconds now,
                                     std::chrono::nanoseconds offset) const noexcept;
  /// The trigger instant of @p tick's slot on CLOCK_MONOTONIC (the inverse of tick_at).
  [[nodiscard]] std::chrono::nanoseconds slot_trigger(
      std::int64_t tick, std::chrono::nanoseconds offset) const noexcept {
    return cell_.epoch_any_thread() + tick * cell_.config().period + offset;
  }
  /// Renders the frame triggered at @p triggered (CLOCK_MONOTONIC, when the camera got the
  /// trigger) as frame @p frame_id into @p image (width x height Mono8), waiting for the arm
  /// until @p deadline. False (image untouched) when the poses did not come in time or are gone.
  /// Camera thread; not RT.
  bool render(std::chrono::nanoseconds triggered, std::uint64_t frame_id,
              std::span<std::uint8_t> image, std::chrono::nanoseconds deadline) noexcept;

  [[nodiscard]] int width() const noexcept { return width_; }
  [[nodiscard]] int height() const noexcept { return height_; }
  [[nodiscard]] std::chrono::nanoseconds cell_period() const noexcept {
    return cell_.config().period;
  }

 private:
  SimCell& cell_;
  LineCurve curve_;
  LineRenderer renderer_;
  int width_;
  int height_;
  ExposurePoses exposure_;
};

}  // namespace linetrack::drivers::sim
