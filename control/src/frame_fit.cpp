#include "frame_fit.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

namespace linetrack::control {

bool FrameFit::fit_rt(std::span<const Vec3> p, std::span<const bool> ok, int degree, double s0,
                      double halfwidth) noexcept {
  s0_ = s0;
  degree_ = -1;
  n_ = 0;
  halfwidth_ = halfwidth;
  if (halfwidth_ > 0.0) {
    for (std::size_t i = 0; i < p.size() && n_ < kMaxPoints; ++i) {
      if (ok[i]) {
        x_[n_] = p[i].x();
        y_[n_] = p[i].y();
        ++n_;
      }
    }
  }
  const bool local = n_ >= kMinLocalPoints;
  if (degree < 0) {
    return local;
  }
  const int d = std::min(degree, kMaxDegree);
  std::size_t n = 0;
  double x_lo = std::numeric_limits<double>::infinity();
  double x_hi = -std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (ok[i]) {
      ++n;
      x_lo = std::min(x_lo, p[i].x());
      x_hi = std::max(x_hi, p[i].x());
    }
  }
  // The fit needs its points spread along the line: where the path ends the look-ahead rows all
  // look at its end point, the normal matrix is singular and the polynomial anything (seen: the
  // desired joints jumping at 100x the acceleration limit on sim-fast once the path had ended).
  if (n < 2 * static_cast<std::size_t>(d + 1) || x_hi - x_lo < kMinSmoothingSpanM) {
    return local;
  }
  const Eigen::Index m = static_cast<Eigen::Index>(d) + 1;
  Eigen::Matrix<double, kMaxDegree + 1, kMaxDegree + 1> ata =
      Eigen::Matrix<double, kMaxDegree + 1, kMaxDegree + 1>::Zero();
  Eigen::Matrix<double, kMaxDegree + 1, 1> atb = Eigen::Matrix<double, kMaxDegree + 1, 1>::Zero();
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (!ok[i]) {
      continue;
    }
    Eigen::Matrix<double, kMaxDegree + 1, 1> basis =
        Eigen::Matrix<double, kMaxDegree + 1, 1>::Zero();
    double q = 1.0;
    const double ds = (p[i].x() - s0_) * 10.0;  // decimetres keep the normal matrix tame
    for (Eigen::Index k = 0; k < m; ++k) {
      basis[k] = q;
      q *= ds;
    }
    ata += basis * basis.transpose();
    atb += basis * p[i].y();
  }
  for (Eigen::Index k = m; k <= kMaxDegree; ++k) {
    ata(k, k) = 1.0;
  }
  coeff_ = ata.ldlt().solve(atb);
  degree_ = d;
  return true;
}

bool FrameFit::at_rt(double along, double& lateral) const noexcept {
  if (local_rt(along, lateral)) {
    return true;
  }
  if (degree_ < 0) {
    return false;
  }
  lateral = global_rt(along);
  return true;
}

bool FrameFit::local_rt(double along, double& lateral) const noexcept {
  if (n_ < kMinLocalPoints) {
    return false;
  }
  // The points within the window, in units of the halfwidth about along (a tame normal matrix).
  constexpr double kSide = 0.1;        // a point this close to along counts on neither side
  constexpr std::size_t kMinSide = 2;  // points each side: a one-sided quadratic extrapolates
  constexpr double kFill = 0.5;        // the nearest to either end of the window at least
  Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
  Eigen::Vector3d atb = Eigen::Vector3d::Zero();
  std::size_t m = 0;
  std::size_t below = 0;
  std::size_t above = 0;
  double lo = 0.0;
  double hi = 0.0;
  for (std::size_t i = 0; i < n_; ++i) {
    const double u = (x_[i] - along) / halfwidth_;
    const double a = std::abs(u);
    if (a >= 1.0) {
      continue;
    }
    below += u < -kSide ? 1 : 0;
    above += u > kSide ? 1 : 0;
    lo = std::min(lo, u);
    hi = std::max(hi, u);
    const double c = 1.0 - a * a * a;
    const double w = c * c * c;  // tricube
    const Eigen::Vector3d b(1.0, u, u * u);
    ata += w * b * b.transpose();
    atb += w * y_[i] * b;
    ++m;
  }
  // The points must fill the window, not bunch in its middle (the path's end, where every row
  // sees its end point and a rotation error makes them differ a little: there the quadratic was
  // anything, 10 limited setpoints on a textured plane).
  if (m < kMinLocalPoints || below < kMinSide || above < kMinSide || lo > -kFill || hi < kFill) {
    return false;
  }
  lateral = ata.ldlt().solve(atb)[0];
  return true;
}

double FrameFit::global_rt(double along) const noexcept {
  const double ds = (along - s0_) * 10.0;
  double lateral = 0.0;
  double q = 1.0;
  for (int k = 0; k <= degree_; ++k) {
    lateral += coeff_[k] * q;
    q *= ds;
  }
  return lateral;
}

}  // namespace linetrack::control
