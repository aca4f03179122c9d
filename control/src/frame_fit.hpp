#pragma once
/// @file
/// Private to control/: the least-squares polynomial (lateral over along-track) through one
/// frame's line points that the upper level smooths them with (control.smoothing_degree).

#include <Eigen/Core>
#include <cstddef>
#include <limits>
#include <span>

#include "linetrack/control/types.hpp"

namespace linetrack::control {

class FrameFit {
 public:
  static constexpr int kMaxDegree = 3;

  /// Fits @p degree (0..3) through the points @p p where @p ok, along-track about @p s0, with
  /// 2 (degree + 1) points at least spread over kMinSmoothingSpanM. False: the frame's points
  /// are to be used as measured. RT-safe.
  ///
  /// (Tried on the line with a 25-degree kink, where a frame's cubic is off its points by up to
  /// 1.8 mm (on the shipped line 0.16 mm at most, 534 frames): a split at the worst point into
  /// two polynomials, blended over a few mm. The max path error at 0.3 m/s fell from 1.19 to
  /// 0.51 mm, but the sharper corner, different in every frame, needed the limiter 13 times at
  /// 0.3 m/s and 29 at 0.7 (the cubic: 0 and 9). Not kept: docs/speed.md.)
  bool fit_rt(std::span<const Vec3> p, std::span<const bool> ok, int degree, double s0) noexcept;
  /// The fitted lateral position at @p along. RT-safe.
  [[nodiscard]] double at_rt(double along) const noexcept;

 private:
  Eigen::Matrix<double, kMaxDegree + 1, 1> coeff_ =
      Eigen::Matrix<double, kMaxDegree + 1, 1>::Zero();
  int degree_ = -1;
  double s0_ = 0.0;
};

}  // namespace linetrack::control
