#include "linetrack/drivers/sim/frame_renderer.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "linetrack/drivers/clock.hpp"

namespace linetrack::drivers::sim {
FrameRenderer::FrameRenderer(SimCell& cell)
    : cell_(cell),
      curve_(cell.config().line_points),
      renderer_(curve_, cell.config().intrinsics, cell.config().render),
      width_(cell.config().intrinsics.width_px),
      height_(cell.config().intrinsics.height_px) {}

std::int64_t FrameRenderer::tick_at(std::chrono::nanoseconds now,
                                    std::chrono::nanoseconds offset) const noexcept {
  const std::chrono::nanoseconds t = now - cell_.epoch_any_thread() - offset;
  const std::chrono::nanoseconds period = cell_.config().period;
  return t.count() < 0 ? -1 : t / period;
}

bool FrameRenderer::render(std::chrono::nanoseconds triggered, std::uint64_t frame_id,
                           std::span<std::uint8_t> image,
                           std::chrono::nanoseconds deadline) noexcept {
  const auto w = static_cast<std::size_t>(width_);
  if (image.size() < w * static_cast<std::size_t>(height_)) {
    return false;
  }
  const std::chrono::nanoseconds centre =
      triggered - cell_.epoch_any_thread() +
      std::chrono::nanoseconds(std::llround(cell_.config().truth.time_offset_s * 1e9));
  MonotonicClock clock;
  while (true) {
    const DriverStatus s = cell_.try_exposure(centre, exposure_);
    if (s == DriverStatus::kOk) {
      break;
    }
    const std::chrono::nanoseconds now = clock.now();
    if (s == DriverStatus::kFault || now >= deadline) {
      return false;
    }
    sleep_until_monotonic(std::min(deadline, now + std::chrono::microseconds(200)));
  }
  for (int r = 0; r < height_; ++r) {
    renderer_.render_row_rt(exposure_, frame_id, r,
                            image.subspan(static_cast<std::size_t>(r) * w, w));
  }
  return true;
}

}  // namespace linetrack::drivers::sim
