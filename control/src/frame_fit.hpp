#pragma once
/// @file
/// Private to control/: the least-squares polynomial (lateral over along-track) through one
/// frame's line points that the upper level smooths them with (control.smoothing_degree), over
/// the whole frame or, with control.smoothing_halfwidth_m, locally about each point asked for.

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <limits>
#include <span>

#include "linetrack/control/types.hpp"
#include "linetrack/control/upper_level.hpp"

namespace linetrack::control {

class FrameFit {
 public:
  static constexpr int kMaxDegree = 3;
  static constexpr std::size_t kMaxPoints = kMaxLookahead + 1;

  /// Fits @p degree (0..3, or -1 for none) through the points @p p where @p ok, along-track
  /// about @p s0, with 2 (degree + 1) points at least spread over kMinSmoothingSpanM; with
  /// @p halfwidth > 0 keeps the points for a local fit (at_rt). False: neither is possible and
  /// the frame's points are to be used as measured. RT-safe.
  ///
  /// (Tried on the line with a 25-degree kink, where a frame's cubic is off its points by up to
  /// 1.8 mm (on the shipped line 0.16 mm at most, 534 frames): a split at the worst point into
  /// two polynomials, blended over a few mm. The max path error at 0.3 m/s fell from 1.19 to
  /// 0.51 mm, but the sharper corner, different in every frame, needed the limiter 13 times at
  /// 0.3 m/s and 29 at 0.7 (the cubic: 0 and 9). Not kept: docs/speed.md. The local fit below
  /// with the rows on a fine grid and the plan's envelope at 2.5 mm does it.)
  bool fit_rt(std::span<const Vec3> p, std::span<const bool> ok, int degree, double s0,
              double halfwidth = 0.0) noexcept;
  /// The smoothed lateral position at @p along. With a halfwidth: the weighted least-squares
  /// quadratic through the points within +-halfwidth of @p along (tricube weights: LOESS), where
  /// at least kMinLocalPoints lie in the window, two on either side and filling it to half its
  /// width; elsewhere (the frame's ends, a cover, rows too sparse) the whole frame's polynomial.
  /// False where there is neither (the caller takes the points as measured). A local fit cuts a
  /// corner by about a fourteenth of the halfwidth times the slope change (a 25-degree kink,
  /// +-8 mm: 0.25 mm at the vertex, a bend of 11 mm radius), where a frame's cubic rounds it
  /// over the whole frame (1.2 mm on sim-fast); it smooths less (tried: blended into the cubic
  /// where the two agree within 0.1 mm, the blend's seams bent the desired path at the kink and
  /// the limiter acted 1 to 3 times per set speed on sim-fast). RT-safe.
  [[nodiscard]] bool at_rt(double along, double& lateral) const noexcept;

 private:
  static constexpr std::size_t kMinLocalPoints = 6;

  [[nodiscard]] bool local_rt(double along, double& lateral) const noexcept;
  [[nodiscard]] double global_rt(double along) const noexcept;

  Eigen::Matrix<double, kMaxDegree + 1, 1> coeff_ =
      Eigen::Matrix<double, kMaxDegree + 1, 1>::Zero();
  int degree_ = -1;
  double s0_ = 0.0;
  double halfwidth_ = 0.0;
  std::array<double, kMaxPoints> x_{};  ///< the measured points (local fit only)
  std::array<double, kMaxPoints> y_{};
  std::size_t n_ = 0;
};

}  // namespace linetrack::control
