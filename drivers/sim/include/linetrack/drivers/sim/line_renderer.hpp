#pragma once
/// @file
/// Renders rows of the simulated camera image: a dark cable on a bright work plane seen through
/// a pinhole camera, with anti-aliased edges, Gaussian optical blur, optional motion blur and
/// Gaussian pixel noise. The noise of a pixel is an entry of a table of 2^16 standard normal
/// samples, walked along each row from a start and with an odd stride hashed from (seed, frame,
/// row): independent of the order in which rows are rendered, so rendering only the requested
/// rows gives exactly the pixels of a full-frame render.

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "linetrack/control/types.hpp"
#include "linetrack/drivers/sim/line_curve.hpp"
#include "linetrack/vision/intrinsics.hpp"

namespace linetrack::drivers::sim {

struct RenderConfig {
  double background = 200.0;
  double line_grey = 40.0;
  double line_width_m = 0.003;
  double blur_sigma_px = 0.8;
  double noise_sigma = 2.0;
  std::uint64_t seed = 1;
};

inline constexpr std::size_t kMaxMotionSamples = 16;
inline constexpr std::size_t kNoiseTableSize = std::size_t{1} << 16U;

/// Camera poses (in the frame of the true work plane, z = 0 on the plane) spread over one
/// exposure; a single pose means no motion blur.
struct ExposurePoses {
  std::size_t count = 1;
  std::array<control::Pose, kMaxMotionSamples> camera_in_work{};
};

class LineRenderer {
 public:
  LineRenderer(const LineCurve& curve, const vision::Intrinsics& intrinsics,
               const RenderConfig& config);

  /// Renders image row @p row of frame @p frame_id into @p out (width pixels). RT-safe.
  void render_row_rt(const ExposurePoses& poses, std::uint64_t frame_id, int row,
                     std::span<std::uint8_t> out) const noexcept;

  /// Sub-pixel column where the cable centre crosses row @p row for one camera pose, or a
  /// negative value when it does not cross the row inside the image (evaluation only).
  /// New noise (setup time: rebuilds the table).
  void reseed(std::uint64_t seed);

  [[nodiscard]] double line_column(const control::Pose& camera_in_work, double row) const noexcept;

 private:
  const LineCurve& curve_;
  vision::Intrinsics intrinsics_;
  RenderConfig config_;
  std::vector<double> noise_;
  std::vector<std::uint8_t> plain_;  // background + noise, per table entry
};

}  // namespace linetrack::drivers::sim
