#pragma once
/// @file
/// The simulated cable: a natural cubic spline y(x) through points on the work plane.

#include <array>
#include <cstdint>
#include <span>
#include <vector>

namespace linetrack::drivers::sim {

class LineCurve {
 public:
  /// @p points: [x, y] in metres with strictly increasing x (at least 2).
  explicit LineCurve(std::span<const std::array<double, 2>> points);

  /// y, y' and y'' at one x (one segment lookup): what the closest-point search needs.
  struct Point {
    double y;
    double slope;
    double second;
  };
  [[nodiscard]] Point eval_rt(double x) const noexcept;
  /// Lateral position y at along-track x (linear extension beyond the ends). RT-safe.
  [[nodiscard]] double y_rt(double x) const noexcept;
  [[nodiscard]] double slope_rt(double x) const noexcept;
  [[nodiscard]] double second_derivative_rt(double x) const noexcept;
  [[nodiscard]] double curvature_rt(double x) const noexcept;
  /// Signed distance of (x, y) from the curve (positive on the +y side), exact (Newton on the
  /// closest point). RT-safe.
  [[nodiscard]] double signed_distance_rt(double x, double y) const noexcept {
    double t = x;
    return signed_distance_rt(x, y, t);
  }
  /// The same from the closest-point parameter @p t (a neighbour's), which it updates: a
  /// start already near the answer saves Newton steps.
  [[nodiscard]] double signed_distance_rt(double x, double y, double& t) const noexcept;
  [[nodiscard]] double x_min() const noexcept { return x_.front(); }
  [[nodiscard]] double x_max() const noexcept { return x_.back(); }

 private:
  [[nodiscard]] std::size_t segment(double x) const noexcept;
  /// eval_rt with the segment of the last call in @p seg: kept while x stays in it (the
  /// closest-point search's steps are well inside one), else looked up and updated.
  [[nodiscard]] Point eval_near_rt(double x, std::size_t& seg) const noexcept;
  static constexpr std::size_t kNoSegment = ~std::size_t{0};
  std::vector<double> x_;
  // The segment of x without a binary search: the knot interval of each of kBuckets equal
  // slices of [x_min, x_max], corrected by a step or two (the renderer asks millions of times).
  static constexpr std::size_t kBuckets = 4096;
  std::vector<std::uint32_t> bucket_;
  double bucket_scale_ = 0.0;
  std::vector<double> y_;
  std::vector<double> m_;  // second derivatives at the knots
  // Per segment the cubic in t = x - x_i: y = c0 + c1 t + c2 t^2 + c3 t^3 (Horner).
  std::vector<std::array<double, 4>> poly_;
};

}  // namespace linetrack::drivers::sim
