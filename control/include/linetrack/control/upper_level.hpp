#pragma once
/// @file
/// The upper level (paper sec. 1): the desired TCP trajectory for the current and the next
/// steps, from the line points the camera sees ahead of the TCP.

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>

#include "linetrack/control/camera_module.hpp"
#include "linetrack/control/reference_path.hpp"
#include "linetrack/control/speed_plan.hpp"

namespace linetrack::control {

inline constexpr std::size_t kMaxLookahead = 63;

/// Image measurements of one frame, one per look-ahead step i = 0..count-1 (i = 0: middle row).
struct LookaheadRows {
  std::size_t count = 0;
  std::array<double, kMaxLookahead + 1> xi{};
  std::array<double, kMaxLookahead + 1> eta{};
  std::array<bool, kMaxLookahead + 1> valid{};
};

/// How repeated measurements of one step (seen in several frames) become its desired position.
enum class Fusion : std::uint8_t {
  kNewest,  ///< the newest frame's measurement replaces older ones (paper, eq. 1)
  kMean,    ///< the mean of all measurements so far: less jitter between cycles at high rates
};

struct UpperLevelConfig {
  /// Look-ahead steps on the camera's grid: row i of the frame of step j sees step j + i x
  /// stride.
  std::size_t lookahead_steps = 7;
  /// The camera's interval in loop steps (camera.every_cycles): frames come every stride
  /// steps, the desired positions between their steps are interpolated for the loop's grid.
  std::size_t stride = 1;
  Fusion fusion = Fusion::kNewest;
  /// Degree of a least-squares polynomial (lateral over along-track) through the points of one
  /// frame before they become desired positions; -1 uses every point as measured (eq. 1). A
  /// frame whose measured points span less than kMinSmoothingSpanM along the line is taken as
  /// measured.
  int smoothing_degree = -1;
  /// > 0 and rows_on_grid: the frame's points are smoothed by a local quadratic within +- this
  /// along the line about each grid point (FrameFit), the frame's polynomial (if any) only where
  /// the window holds too few points; 0: the frame's polynomial everywhere.
  double smoothing_halfwidth_m = 0.0;
  /// The speed whose camera steps make the line's grid (and, following a plan, the rows'
  /// least spacing); 0: the reference's cruise speed.
  double grid_speed_mps = 0.0;
  /// Following a plan: the rows lie one grid step apart from the current step's position on,
  /// whatever the plan's speed (the image read evenly, every grid point measured by every frame
  /// that sees it), instead of at the plan's steps spread to at least the grid's spacing.
  bool rows_on_grid = false;
  /// The fastest the plan may go (0: grid_speed_mps): with rows_on_grid the grid is finer than
  /// the plan's steps, and this is the speed at which the steps the plan commits stay in view.
  double max_plan_speed_mps = 0.0;
};

/// The least along-track spread of a frame's points that the smoothing polynomial is fitted to.
inline constexpr double kMinSmoothingSpanM = 0.01;

/// Lateral desired offsets (work y) per absolute step, held beyond the newest measured step.
class DesiredLateral {
 public:
  static constexpr std::size_t kCapacity = 256;
  static constexpr std::size_t kMaxFitPoints = 16;
  /// Refused steps a side's fit (the continuation past the newest, a bridge's ends) may skip.
  static constexpr std::size_t kMaxSkippedSteps = 3;
  /// @p stride: the spacing of the measured steps (UpperLevelConfig::stride); a step between
  /// two measured ones closer than that is interpolated, a wider hole bridged between its two
  /// sides, beyond the newest the line goes on along the parabola of the newest @p fit_points
  /// (or the slope of the newest two). Setup time.
  /// @p fit_points (0, or 3 to kMaxFitPoints): past the newest step the line goes on along the
  /// parabola through the newest that many; 0: along the newest two's slope.
  explicit DesiredLateral(std::size_t stride = 1, std::size_t fit_points = 0) noexcept
      : stride_(static_cast<std::int64_t>(std::max<std::size_t>(stride, 1))),
        fit_points_(fit_points >= 3 ? std::min(fit_points, kMaxFitPoints) : 0) {}
  void reset_rt(double lateral) noexcept;
  /// Adds a measurement of @p step, fused with earlier ones of the same step by @p fusion.
  void add_rt(std::int64_t step, double lateral, Fusion fusion) noexcept;
  [[nodiscard]] double get_rt(std::int64_t step) const noexcept;
  [[nodiscard]] std::int64_t newest_step() const noexcept { return newest_; }

 private:
  /// The line at one end of the measured steps, from that end's side (fit_side_rt).
  struct SideFit {
    std::size_t points = 0;  ///< >= 3: value, slope and curvature; 2: value and slope; 1: value
    double value = 0.0;
    double slope = 0.0;      ///< per stride
    double curvature = 0.0;  ///< second derivative, per stride squared
    std::int64_t span = 0;   ///< strides from end to the farthest point used, plus one
  };
  /// The line at the measured step @p end from its measured neighbours on one side (@p dir -1:
  /// before it, +1: after it, up to the newest): the least-squares parabola through up to
  /// @p want of them (end included, up to kMaxSkippedSteps refused steps skipped) evaluated at
  /// end; through two, their line.
  [[nodiscard]] SideFit fit_side_rt(std::int64_t end, std::int64_t dir,
                                    std::size_t want) const noexcept;

  std::array<double, kCapacity> lateral_{};
  std::array<double, kCapacity> sum_{};
  std::array<std::uint32_t, kCapacity> count_{};
  std::array<std::int64_t, kCapacity> step_{};
  std::int64_t newest_ = -1;
  double initial_ = 0.0;
  std::int64_t stride_ = 1;
  std::size_t fit_points_ = 0;
};

class UpperLevel {
 public:
  UpperLevel(const ReferencePath& path, const CameraModule& camera, const UpperLevelConfig& config,
             std::chrono::nanoseconds period);

  void reset_rt(double initial_lateral) noexcept { desired_.reset_rt(initial_lateral); }

  /// eq. 8: the normalised row coordinate eta for steps j..j+N in the image of step j (taken
  /// at camera pose @p camera), from the reference trajectory. RT-safe.
  void plan_rt(std::int64_t j, const Pose& camera, const CalibrationParams& params,
               LookaheadRows& rows) const noexcept;

  /// eqs. 1, 3: desired lateral positions for the validly measured steps of frame j: each row's
  /// measurement goes to the grid point nearest to the along-track position it was planned for.
  /// Returns the number of points updated. RT-safe.
  std::size_t update_rt(std::int64_t j, const Pose& camera, const LookaheadRows& rows,
                        const CalibrationParams& params) noexcept;

  /// Desired flange pose of step @p step (reference along-track, height and orientation;
  /// lateral from the camera). RT-safe.
  [[nodiscard]] Pose desired_flange_rt(std::int64_t step) const noexcept {
    return flange_at_rt(along_rt(step));
  }
  /// The desired flange pose where the path is at along-track @p along. RT-safe.
  [[nodiscard]] Pose flange_at_rt(double along) const noexcept;
  /// The along-track position of the newest measured grid point (-inf before any).
  [[nodiscard]] double newest_along_rt() const noexcept {
    return desired_.newest_step() < 0 ? -std::numeric_limits<double>::infinity()
                                      : grid_along(desired_.newest_step());
  }
  /// The work frame's lateral axis (work y) in the base frame.
  [[nodiscard]] Vec3 lateral_axis() const noexcept {
    return path_.config().work_frame.linear().col(1);
  }
  /// The plan the steps follow (time scaling); nullptr: the reference path's fixed profile.
  void use_plan(const SpeedPlan* plan) noexcept { plan_ = plan; }
  [[nodiscard]] double desired_lateral_rt(std::int64_t step) const noexcept {
    return lateral_at_rt(along_rt(step));
  }
  /// The line's desired lateral position at along-track @p along: a Catmull-Rom cubic through
  /// the four nearest points of the grid (each measured, bridged or continued: DesiredLateral).
  /// RT-safe.
  [[nodiscard]] double lateral_at_rt(double along) const noexcept;
  [[nodiscard]] double along_rt(std::int64_t step) const noexcept;
  /// The along-track position row @p i of the frame of step @p j is planned for (eq. 8): its
  /// step's, j + i stride; following a plan (time scaling), i grid steps ahead where that is
  /// farther (the plan slower than the programmed speed), up to the path's end.
  [[nodiscard]] double row_along_rt(std::int64_t j, std::size_t i) const noexcept;

 private:
  [[nodiscard]] double grid_along(std::int64_t g) const noexcept {
    return grid_origin_ + static_cast<double>(g) * grid_step_;
  }

  const ReferencePath& path_;
  const SpeedPlan* plan_ = nullptr;
  const CameraModule& camera_;
  UpperLevelConfig config_;
  std::chrono::nanoseconds period_;
  /// The line is kept on a grid along the path, not per step: where the plan's speed changes
  /// (the start and stop, time scaling) a point stays where it was measured. Point g lies at
  /// grid_origin_ + g grid_step_; the grid is the camera's steps at the programmed speed, so
  /// that there a frame's rows fall one on each point.
  double grid_origin_ = 0.0;
  double grid_step_ = 1.0;
  DesiredLateral desired_;
  Pose tcp_to_flange_;
};

}  // namespace linetrack::control
