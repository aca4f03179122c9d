#pragma once
/// @file
/// Renders rows of the simulated camera image: a dark cable on a bright work plane seen through
/// a camera (pinhole and lens distortion: vision::Intrinsics), with anti-aliased edges, Gaussian
/// optical blur, optional motion blur, vignetting and uneven illumination (the irradiance scales
/// plane and cable alike), the plane's texture, the cable's texture, width variation and glints
/// (surface.hpp), stretches where the cable is covered, straight cables crossing it, and
/// Gaussian pixel noise. The
/// noise of a pixel is an entry of a table of 2^16 standard normal samples, walked along each row
/// from a start and with an odd stride hashed from (seed, frame, row): independent of the order in
/// which rows are rendered, so rendering only the requested rows gives exactly the pixels of a
/// full-frame render.

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "linetrack/control/types.hpp"
#include "linetrack/drivers/sim/line_curve.hpp"
#include "linetrack/drivers/sim/surface.hpp"
#include "linetrack/vision/intrinsics.hpp"

namespace linetrack::drivers::sim {

inline constexpr std::size_t kMaxLineGaps = 8;

/// A stretch where the cable is covered (by a clamp, a cover, a hand): along-track [begin, end]
/// of the line's closest point, in metres of the line's own x.
struct LineGap {
  double begin_m = 0.0;
  double end_m = 0.0;
};

inline constexpr std::size_t kMaxCrossings = 4;

/// A straight cable lying across the followed one (same width and grey), through the followed
/// line's point at along-track @p x_m, at @p angle_rad to the work plane's x axis.
struct Crossing {
  double x_m = 0.0;
  double angle_rad = 0.0;
};

struct RenderConfig {
  double background = 200.0;
  double line_grey = 40.0;
  double line_width_m = 0.003;
  double blur_sigma_px = 0.8;
  double noise_sigma = 2.0;
  /// Light lost towards the image corners (natural vignetting and the lamp's cone): the
  /// irradiance falls as 1 - vignetting x rho^2, rho the distance from the principal point over
  /// the farthest corner's (0: none; 0.4: 40 % darker in that corner).
  double vignetting = 0.0;
  /// Uneven illumination: the irradiance changes by this fraction across the image's width,
  /// linearly, brighter to the right for a positive value (a lamp to one side of the camera).
  double illumination_gradient = 0.0;
  /// The plane's reflectance varies by up to +- this fraction of its mean (PlaneTexture).
  double background_texture = 0.0;
  /// The cable's grey varies along it by up to +- this fraction of the contrast (a braid or a
  /// print: features of 3 mm).
  double line_texture = 0.0;
  /// The cable's width varies along it by up to +- this fraction (features of 25 mm).
  double width_variation = 0.0;
  /// Specular glints on the cable, per metre on average: 2 mm long, a third of its width wide,
  /// twice the plane's grey (the sensor saturates).
  double glints_per_m = 0.0;
  std::array<Crossing, kMaxCrossings> crossings{};
  std::size_t crossing_count = 0;
  /// Covered stretches: the plane's grey over the cable there (sorted, disjoint).
  std::array<LineGap, kMaxLineGaps> gaps{};
  std::size_t gap_count = 0;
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
  /// Only the pixels [begin, end) of that row (the rest of @p out untouched), each exactly as
  /// the whole row's render gives it: the row's coarse pass runs in full, the per-pixel work
  /// only over the window (and back to the start of a cable's band that reaches into it: its
  /// pixels are computed in order). RT-safe.
  void render_row_rt(const ExposurePoses& poses, std::uint64_t frame_id, int row,
                     std::span<std::uint8_t> out, int begin, int end) const noexcept;

  /// New noise (setup time: rebuilds the table).
  void reseed(std::uint64_t seed);

  /// Sub-pixel column where the cable centre crosses row @p row for one camera pose, or a
  /// negative value when it does not cross the row inside the image (evaluation only).
  [[nodiscard]] double line_column(const control::Pose& camera_in_work, double row) const noexcept;
  /// The cable's width at along-track @p t (RenderConfig::width_variation).
  [[nodiscard]] double line_width_at(double t) const noexcept;
  [[nodiscard]] const Glints& glints() const noexcept { return glints_; }

 private:
  /// The cable's point at along-track @p t lies under a cover (RenderConfig::gaps).
  [[nodiscard]] bool covered(double t) const noexcept;

  /// A crossing cable as a line on the plane: its point and unit normal.
  struct CrossingLine {
    double px;
    double py;
    double nx;
    double ny;
  };

  const LineCurve& curve_;
  vision::Intrinsics intrinsics_;
  RenderConfig config_;
  PlaneTexture texture_;
  Glints glints_;
  TrackNoise cable_texture_;  // the cable's own texture along it
  TrackNoise cable_width_;    // and its width variation
  std::array<CrossingLine, kMaxCrossings> crossing_lines_{};
  std::vector<double> noise_;
  std::vector<std::uint8_t> plain_;  // background + noise, per table entry
  double corner2_ = 1.0;             // squared distance of the farthest corner (px^2)
  std::vector<double> column_gain_;  // the irradiance's column part, on the principal row
  std::vector<double> column_tilt_;  // the gradient's factor by column
  std::size_t lens_stride_ = 0;      // entries per row of the lens tables
  // The undistorted rays at whole and half columns (a lens only). Floats: 3e-8 of a normalised
  // coordinate is 3e-5 of a pixel, and half the memory to fill at set-up (7 MB at 768 x 576).
  std::vector<float> lens_xi_;
  std::vector<float> lens_eta_;
};

}  // namespace linetrack::drivers::sim
