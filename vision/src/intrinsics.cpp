#include "linetrack/vision/intrinsics.hpp"

#include <cmath>

namespace linetrack::vision {

void Distortion::distort(double x, double y, double& xd, double& yd) const noexcept {
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * k2);
  xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
  yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
}

bool Distortion::undistort_from(double xd, double yd, double& x, double& y) const noexcept {
  // Newton on F(x, y) = distort(x, y) - (xd, yd), from the distorted point itself (undistort):
  // the map is near the identity over a lens' field, so a few steps reach 1e-12.
  for (int it = 0; it < 20; ++it) {
    double fx = 0.0;
    double fy = 0.0;
    distort(x, y, fx, fy);
    fx -= xd;
    fy -= yd;
    if (std::abs(fx) < 1e-12 && std::abs(fy) < 1e-12) {
      return true;
    }
    const double r2 = x * x + y * y;
    const double radial = 1.0 + r2 * (k1 + r2 * k2);
    const double dradial = 2.0 * k1 + 4.0 * k2 * r2;  // d radial / d(r^2) x 2
    // Jacobian of distort (d r^2 / dx = 2x).
    const double a = radial + x * dradial * x + 2.0 * p1 * y + 6.0 * p2 * x;
    const double b = x * dradial * y + 2.0 * p1 * x + 2.0 * p2 * y;
    const double c = y * dradial * x + 2.0 * p1 * x + 2.0 * p2 * y;
    const double d = radial + y * dradial * y + 6.0 * p1 * y + 2.0 * p2 * x;
    const double det = a * d - b * c;
    if (!(std::abs(det) > 1e-9)) {
      return false;  // the map folds here
    }
    x -= (d * fx - b * fy) / det;
    y -= (-c * fx + a * fy) / det;
    if (!std::isfinite(x) || !std::isfinite(y)) {
      return false;
    }
  }
  return false;
}

}  // namespace linetrack::vision
