#pragma once
/// @file
/// The simulated cable: a natural cubic spline y(x) through points on the work plane.

#include <array>
#include <span>
#include <vector>

namespace linetrack::drivers::sim {

class LineCurve {
 public:
  /// @p points: [x, y] in metres with strictly increasing x (at least 2).
  explicit LineCurve(std::span<const std::array<double, 2>> points);

  /// Lateral position y at along-track x (linear extension beyond the ends). RT-safe.
  [[nodiscard]] double y_rt(double x) const noexcept;
  [[nodiscard]] double slope_rt(double x) const noexcept;
  [[nodiscard]] double second_derivative_rt(double x) const noexcept;
  [[nodiscard]] double curvature_rt(double x) const noexcept;
  /// Signed distance of (x, y) from the curve (positive on the +y side), exact (Newton on the
  /// closest point). RT-safe.
  [[nodiscard]] double signed_distance_rt(double x, double y) const noexcept;
  [[nodiscard]] double x_min() const noexcept { return x_.front(); }
  [[nodiscard]] double x_max() const noexcept { return x_.back(); }

 private:
  [[nodiscard]] std::size_t segment(double x) const noexcept;
  std::vector<double> x_;
  std::vector<double> y_;
  std::vector<double> m_;  // second derivatives at the knots
};

}  // namespace linetrack::drivers::sim
