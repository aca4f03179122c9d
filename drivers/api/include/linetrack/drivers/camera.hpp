#pragma once
/// @file
/// The camera as the loop sees it: the newest complete Mono8 frame with the stamp of the trigger
/// that exposed it, read row by row.

#include <chrono>
#include <cstdint>
#include <span>

#include "linetrack/drivers/robot_interface.hpp"

namespace linetrack::drivers {

struct FrameInfo {
  std::uint64_t frame_id = 0;
  /// Trigger instant on CLOCK_MONOTONIC: the controller's nominal exposure time.
  std::chrono::nanoseconds trigger_stamp{0};
  int width = 0;
  int height = 0;
  /// The camera's own timestamp (its clock, raw; 0 when the driver has none).
  std::uint64_t device_stamp = 0;
  /// Arrival of the frame at the host, on CLOCK_MONOTONIC (0 when the driver has none).
  std::chrono::nanoseconds host_stamp{0};
  /// The device's stamp mapped into CLOCK_MONOTONIC (0 when the driver has none): a GigE
  /// camera's clock by its estimated offset, a V4L2 buffer's monotonic stamp as it is.
  std::chrono::nanoseconds device_mono{0};
  /// The slot of the trigger pulse that exposed the frame, for a camera tied to the loop's
  /// pulses (TriggerEvent::tick: the trigger's numbering; the session's camera tap turns it into
  /// the loop's ticks); -1: not tied to a pulse (the step is then found from the trigger stamp).
  std::int64_t trigger_tick = -1;
};

/// What a camera driver counts (hardware drivers; the simulated camera is perfect).
struct CameraStats {
  std::uint64_t frames = 0;       ///< complete frames handed on
  std::uint64_t incomplete = 0;   ///< damaged (missing packets, size mismatch, aborted)
  std::uint64_t timeouts = 0;     ///< not complete in time
  std::uint64_t dropped = 0;      ///< gaps in the frame ids / sequence (never arrived at all)
  std::uint64_t repeated = 0;     ///< the same frame id again
  std::uint64_t overwritten = 0;  ///< complete, but a newer one came before the loop took it
  std::uint64_t missing_packets = 0;
  std::uint64_t resent_packets = 0;
  std::uint64_t late = 0;                  ///< complete more than a period after its trigger
  std::uint64_t trigger_records_lost = 0;  ///< software triggers whose stamp was not kept
  std::uint64_t triggers = 0;              ///< software triggers fired (0 with a trigger line)
  /// Software triggers not fired: the thread woke more than half a period after the slot (the
  /// frame would have been taken for the next step).
  std::uint64_t triggers_skipped = 0;
  /// Frames tied to their trigger by arrival alone (the first, or after a tie by id failed its
  /// check): not handed on.
  std::uint64_t trigger_resyncs = 0;
  /// Complete frames not handed on because their tie to a trigger is not certain: the camera's
  /// stamp lies further than camera.max_stamp_error_s from every trigger (or from the one the
  /// block id names). Depends on load (a trigger delayed on its way to the camera).
  std::uint64_t stamp_rejected = 0;
  /// The largest |camera stamp - stamp delay - trigger| of a frame handed on (ns).
  std::int64_t max_stamp_error_ns = 0;
  /// The sum of those over the frames handed on (with `frames`: the mean; how late exposures
  /// came after their triggers, which displaces what a frame shows by speed x error).
  std::int64_t sum_stamp_error_ns = 0;
  std::uint64_t skipped = 0;    ///< gaps in the embedded frame counter (exposed, never captured)
  std::uint64_t unstamped = 0;  ///< frames without a CLOCK_MONOTONIC stamp (host time used)
};

class Camera {
 public:
  virtual ~Camera() = default;
  /// Makes the newest complete frame not yet taken the current one. kNoData when there is none.
  /// RT-safe; never blocks.
  virtual DriverStatus try_take_frame_rt(FrameInfo& info) noexcept = 0;
  /// Pixels of one row of the current frame; empty when @p row is outside the image. RT-safe.
  virtual std::span<const std::uint8_t> row_rt(int row) noexcept = 0;
  /// The same row, of which only the pixels [begin, end) need to be valid: a camera that renders
  /// on demand (the simulated cell's) need not render the rest, whose values are then
  /// unspecified. The loop reads a search window this way. RT-safe.
  virtual std::span<const std::uint8_t> row_part_rt(int row, int begin, int end) noexcept {
    (void)begin;
    (void)end;
    return row_rt(row);
  }
};

}  // namespace linetrack::drivers
