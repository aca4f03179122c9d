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
  poly_.resize(n - 1);
  for (std::size_t i = 0; i + 1 < n; ++i) {
    const double h = x_[i + 1] - x_[i];
    poly_[i] = {y_[i], (y_[i + 1] - y_[i]) / h - h * (2.0 * m_[i] + m_[i + 1]) / 6.0, 0.5 * m_[i],
                (m_[i + 1] - m_[i]) / (6.0 * h)};
  }
  bucket_scale_ = static_cast<double>(kBuckets) / (x_.back() - x_.front());
  bucket_.resize(kBuckets);
  std::size_t i = 0;
  for (std::size_t b = 0; b < kBuckets; ++b) {
    const double start = x_.front() + static_cast<double>(b) / bucket_scale_;
    while (i + 2 < n && x_[i + 1] <= start) {
      ++i;
    }
    bucket_[b] = static_cast<std::uint32_t>(i);
  }
}

// The index i of the knot interval [x_i, x_i+1) holding x, clamped to the first and last
// interval: (the number of knots <= x) - 1, as std::upper_bound would give it.
std::size_t LineCurve::segment(double x) const noexcept {
  const std::size_t last = x_.size() - 2;
  if (!(x >= x_.front())) {
    return std::isnan(x) ? last : 0;  // upper_bound puts NaN past the end
  }
  const double f = (x - x_.front()) * bucket_scale_;
  std::size_t i = f < static_cast<double>(kBuckets) ? bucket_[static_cast<std::size_t>(f)] : last;
  while (i > 0 && x_[i] > x) {
    --i;
  }
  while (i < last && x_[i + 1] <= x) {
    ++i;
  }
  return i;
}

LineCurve::Point LineCurve::eval_rt(double x) const noexcept {
  // Beyond the ends: the straight extension along the end slope (no curvature).
  if (x < x_.front() || x > x_.back()) {
    const bool front = x < x_.front();
    const std::size_t i = front ? 0 : x_.size() - 2;
    const std::array<double, 4>& c = poly_[i];
    const double h = front ? 0.0 : x_[i + 1] - x_[i];
    const double slope = c[1] + h * (2.0 * c[2] + 3.0 * c[3] * h);
    const double x0 = front ? x_.front() : x_.back();
    const double y0 = front ? y_.front() : y_.back();
    return {y0 + slope * (x - x0), slope, 0.0};
  }
  std::size_t seg = kNoSegment;
  return eval_near_rt(x, seg);
}

LineCurve::Point LineCurve::eval_near_rt(double x, std::size_t& seg) const noexcept {
  if (!(seg < poly_.size() && x >= x_[seg] && x < x_[seg + 1])) {
    if (x < x_.front() || x > x_.back()) {
      seg = kNoSegment;
      return eval_rt(x);
    }
    seg = segment(x);
  }
  const std::array<double, 4>& c = poly_[seg];
  const double t = x - x_[seg];
  return {c[0] + t * (c[1] + t * (c[2] + t * c[3])), c[1] + t * (2.0 * c[2] + 3.0 * c[3] * t),
          2.0 * c[2] + 6.0 * c[3] * t};
}

double LineCurve::y_rt(double x) const noexcept { return eval_rt(x).y; }

double LineCurve::slope_rt(double x) const noexcept {
  return eval_rt(std::clamp(x, x_.front(), x_.back())).slope;
}

double LineCurve::second_derivative_rt(double x) const noexcept { return eval_rt(x).second; }

double LineCurve::curvature_rt(double x) const noexcept {
  const double yp = slope_rt(x);
  return second_derivative_rt(x) / std::pow(1.0 + yp * yp, 1.5);
}

double LineCurve::signed_distance_rt(double x, double y, double& t) const noexcept {
  // Closest point parameter t minimises (t - x)^2 + (y(t) - y)^2 (Newton; converges in 2-3
  // steps because the start value is within a few millimetres of the answer).
  if (!std::isfinite(t)) {
    t = x;
  }
  std::size_t seg = kNoSegment;
  Point p = eval_near_rt(t, seg);
  double yt = p.y;
  double d1 = p.slope;
  for (int it = 0; it < 6; ++it) {
    const double g = (t - x) + (yt - y) * d1;
    const double gp = 1.0 + d1 * d1 + (yt - y) * p.second;
    if (gp <= 1e-12) {
      break;
    }
    const double step = g / gp;
    t -= step;
    p = eval_near_rt(t, seg);
    yt = p.y;
    d1 = p.slope;
    // Quadratic convergence: after a step of 1 um the closest point is off by < 1e-10 m (the
    // step squared times g''/2g', below 30 /m for the curvatures a cable takes), and the
    // distance by no more (a 2.5e-7 th of a pixel here).
    if (std::abs(step) < 1e-6) {
      break;
    }
  }
  const double dx = x - t;
  const double dy = y - yt;  // t stays the closest point found, for the caller's next start
  const double dist = std::sqrt(dx * dx + dy * dy);
  // Sign: side of the tangent normal (-slope, 1).
  return (-d1 * dx + dy) >= 0.0 ? dist : -dist;
}

}  // namespace linetrack::drivers::sim
