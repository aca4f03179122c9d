#include "frame_fit.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "linetrack/control/upper_level.hpp"

namespace linetrack::control {

bool FrameFit::fit_rt(std::span<const Vec3> p, std::span<const bool> ok, int degree,
                      double s0) noexcept {
  s0_ = s0;
  degree_ = -1;
  if (degree < 0) {
    return false;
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
    return false;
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

double FrameFit::at_rt(double along) const noexcept {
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
