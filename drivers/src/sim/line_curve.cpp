#include "linetrack/drivers/sim/line_curve.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace linetrack::drivers::sim {

LineCurve::LineCurve(std::span<const std::array<double, 2>> points) {
  if (points.size() < 2) {
    throw std::invalid_argument("a line needs at least 2 points");
  }
  for (const auto& p : points) {
    if (!x_.empty() && p[0] <= x_.back()) {
      throw std::invalid_argument("line points must have strictly increasing x");
    }
    x_.push_back(p[0]);
    y_.push_back(p[1]);
  }
  // Natural spline: tridiagonal system for the second derivatives (Thomas algorithm).
  const std::size_t n = x_.size();
  m_.assign(n, 0.0);
  if (n > 2) {
    std::vector<double> c(n, 0.0);
    std::vector<double> d(n, 0.0);
    for (std::size_t i = 1; i + 1 < n; ++i) {
      const double h0 = x_[i] - x_[i - 1];
      const double h1 = x_[i + 1] - x_[i];
      const double a = h0;
      double b = 2.0 * (h0 + h1);
      const double cc = h1;
      double rhs = 6.0 * ((y_[i + 1] - y_[i]) / h1 - (y_[i] - y_[i - 1]) / h0);
      b -= a * c[i - 1];
      rhs -= a * d[i - 1];
      c[i] = cc / b;
      d[i] = rhs / b;
    }
    for (std::size_t i = n - 2; i >= 1; --i) {
      m_[i] = d[i] - c[i] * m_[i + 1];
    }
  }
}

std::size_t LineCurve::segment(double x) const noexcept {
  const auto it = std::upper_bound(x_.begin(), x_.end(), x);
  const auto i = static_cast<std::size_t>(std::distance(x_.begin(), it));
  return std::clamp<std::size_t>(i, 1, x_.size() - 1) - 1;
}

double LineCurve::y_rt(double x) const noexcept {
  if (x < x_.front()) {
    return y_.front() + slope_rt(x_.front()) * (x - x_.front());
  }
  if (x > x_.back()) {
    return y_.back() + slope_rt(x_.back()) * (x - x_.back());
  }
  const std::size_t i = segment(x);
  const double h = x_[i + 1] - x_[i];
  const double a = (x_[i + 1] - x) / h;
  const double b = (x - x_[i]) / h;
  return a * y_[i] + b * y_[i + 1] +
         ((a * a * a - a) * m_[i] + (b * b * b - b) * m_[i + 1]) * h * h / 6.0;
}

double LineCurve::slope_rt(double x) const noexcept {
  const double xc = std::clamp(x, x_.front(), x_.back());
  const std::size_t i = segment(xc);
  const double h = x_[i + 1] - x_[i];
  const double a = (x_[i + 1] - xc) / h;
  const double b = (xc - x_[i]) / h;
  return (y_[i + 1] - y_[i]) / h - (3.0 * a * a - 1.0) * h * m_[i] / 6.0 +
         (3.0 * b * b - 1.0) * h * m_[i + 1] / 6.0;
}

double LineCurve::second_derivative_rt(double x) const noexcept {
  if (x < x_.front() || x > x_.back()) {
    return 0.0;
  }
  const std::size_t i = segment(x);
  const double h = x_[i + 1] - x_[i];
  return ((x_[i + 1] - x) * m_[i] + (x - x_[i]) * m_[i + 1]) / h;
}

double LineCurve::curvature_rt(double x) const noexcept {
  const double yp = slope_rt(x);
  return second_derivative_rt(x) / std::pow(1.0 + yp * yp, 1.5);
}

double LineCurve::signed_distance_rt(double x, double y) const noexcept {
  // Closest point parameter t minimises (t - x)^2 + (y(t) - y)^2 (Newton; converges in 2-3
  // steps because the start value is within a few millimetres of the answer).
  double t = x;
  double yt = y_rt(t);
  double d1 = slope_rt(t);
  for (int it = 0; it < 6; ++it) {
    const double g = (t - x) + (yt - y) * d1;
    const double gp = 1.0 + d1 * d1 + (yt - y) * second_derivative_rt(t);
    if (gp <= 1e-12) {
      break;
    }
    const double step = g / gp;
    t -= step;
    yt = y_rt(t);
    d1 = slope_rt(t);
    if (std::abs(step) < 1e-11) {
      break;
    }
  }
  const double dx = x - t;
  const double dy = y - yt;
  const double dist = std::sqrt(dx * dx + dy * dy);
  // Sign: side of the tangent normal (-slope, 1).
  return (-d1 * dx + dy) >= 0.0 ? dist : -dist;
}

}  // namespace linetrack::drivers::sim
