#include "linetrack/control/upper_level.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

namespace linetrack::control {

void DesiredLateral::reset_rt(double lateral) noexcept {
  initial_ = lateral;
  newest_ = -1;
  step_.fill(-1);
}

void DesiredLateral::add_rt(std::int64_t step, double lateral, Fusion fusion) noexcept {
  const auto slot = static_cast<std::size_t>(step) % kCapacity;
  if (step_[slot] != step) {
    step_[slot] = step;
    sum_[slot] = 0.0;
    count_[slot] = 0;
  }
  sum_[slot] += lateral;
  ++count_[slot];
  lateral_[slot] = fusion == Fusion::kMean ? sum_[slot] / count_[slot] : lateral;
  newest_ = std::max(newest_, step);
}

double DesiredLateral::get_rt(std::int64_t step) const noexcept {
  if (newest_ < 0) {
    return initial_;
  }
  if (step > newest_) {
    // Beyond the newest measured step (frames lost, rows outside the image or over a cover):
    // the line is continued, not held flat; holding would bend the future path the feedforward
    // already acts on, and the arm would have to catch up when frames come back. Along the
    // least-squares parabola through the newest fit_points_ steps of the grid where the setup
    // asked for one (they span about 20 mm of path: on a 250 Hz camera's bend the slope alone
    // leaves the square of the distance), for as many strides as it spans, straight on along
    // its slope beyond; else (or with fewer measured) along the newest two's slope. A parabola
    // through a longer stretch would carry an earlier bend's curvature past an inflection.
    std::array<double, kMaxFitPoints> y{};
    std::size_t n = 0;
    const std::size_t want = std::max<std::size_t>(fit_points_, 2);
    for (; n < want; ++n) {
      const std::int64_t at = newest_ - static_cast<std::int64_t>(n) * stride_;
      const auto k = static_cast<std::size_t>(at < 0 ? 0 : at) % kCapacity;
      if (at < 0 || step_[k] != at) {
        break;
      }
      y[n] = lateral_[k];
    }
    const double x = static_cast<double>(step - newest_) / static_cast<double>(stride_);
    if (fit_points_ >= 3 && n == fit_points_) {
      // y = a + b u + c u^2 in u = t + m (t = 0, -1, .., -(n-1): the newest at t = 0), centred
      // (m = (n - 1) / 2): the odd sums of u vanish and the normal equations split.
      const double m = 0.5 * static_cast<double>(n - 1);
      double s0 = 0.0;
      double s1 = 0.0;
      double s2 = 0.0;
      double u2 = 0.0;
      double u4 = 0.0;
      for (std::size_t i = 0; i < n; ++i) {
        const double u = m - static_cast<double>(i);
        s0 += y[i];
        s1 += u * y[i];
        s2 += u * u * y[i];
        u2 += u * u;
        u4 += u * u * u * u;
      }
      const auto nn = static_cast<double>(n);
      const double c = (nn * s2 - u2 * s0) / (nn * u4 - u2 * u2);
      const double b = s1 / u2;
      const double a = (s0 - c * u2) / nn;
      const double h = std::min(x, static_cast<double>(n));
      const double slope_h = b + 2.0 * c * (h + m);
      return a + b * (h + m) + c * (h + m) * (h + m) + slope_h * (x - h);
    }
    if (n >= 2) {
      return y[0] + x * (y[0] - y[1]);
    }
  }
  std::int64_t s = std::min(step, newest_);
  // Walk back to the nearest stored step (a row may have failed in the newest frames).
  for (std::size_t n = 0; n < kCapacity && s >= 0; ++n, --s) {
    const auto slot = static_cast<std::size_t>(s) % kCapacity;
    if (step_[slot] == s) {
      if (s == step) {
        return lateral_[slot];
      }
      // Between two measured steps of the camera's grid (stride > 1): linear in the step, so
      // that the loop's grid sees no staircase. One stride at most: a wider gap (rows that
      // failed) is held as with stride 1.
      for (std::int64_t u = step + 1; u <= s + stride_ && u <= newest_; ++u) {
        const auto up = static_cast<std::size_t>(u) % kCapacity;
        if (step_[up] != u) {
          continue;
        }
        const double w = static_cast<double>(step - s) / static_cast<double>(u - s);
        const double p1 = lateral_[slot];
        const double p2 = lateral_[up];
        // On the regular grid with both outer neighbours: a Catmull-Rom cubic, whose error on
        // a bend falls with the fourth power of the spacing (linear: the square; 0.17 mm mid
        // chord on a 140 mm bend at 14 mm spacing).
        const std::int64_t before = s - stride_;
        const std::int64_t after = u + stride_;
        const auto b = static_cast<std::size_t>(before < 0 ? 0 : before) % kCapacity;
        const auto a = static_cast<std::size_t>(after) % kCapacity;
        if (u - s == stride_ && before >= 0 && step_[b] == before && after <= newest_ &&
            step_[a] == after) {
          const double p0 = lateral_[b];
          const double p3 = lateral_[a];
          return 0.5 * (2.0 * p1 + (p2 - p0) * w + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * w * w +
                        (3.0 * p1 - p0 - 3.0 * p2 + p3) * w * w * w);
        }
        return (1.0 - w) * p1 + w * p2;
      }
      // A wider hole (rows that failed over several frames: a covered stretch of the cable, a
      // glint) with a measured step beyond it: bridged by the cubic Hermite through both sides
      // with the slopes measured at each (one stride further out), not held: holding would put
      // a step of slope x hole into the path where the far side begins.
      for (std::int64_t u = s + stride_ + 1;
           u <= newest_ && u - s < static_cast<std::int64_t>(kCapacity); ++u) {
        const auto up = static_cast<std::size_t>(u) % kCapacity;
        if (step_[up] != u) {
          continue;
        }
        const auto h = static_cast<double>(u - s);
        const double w = static_cast<double>(step - s) / h;
        const double p1 = lateral_[slot];
        const double p2 = lateral_[up];
        // Each side's slope from its own steps: second order (exact on a parabola) from two
        // steps, first order from one, else the chord.
        auto stored = [&](std::int64_t at, double& value) {
          const auto k = static_cast<std::size_t>(at < 0 ? 0 : at) % kCapacity;
          if (at < 0 || at > newest_ || step_[k] != at) {
            return false;
          }
          value = lateral_[k];
          return true;
        };
        const auto d = static_cast<double>(stride_);
        const double chord = (p2 - p1) / h;
        double m1 = chord;
        double m2 = chord;
        double o1 = 0.0;
        double o2 = 0.0;
        if (stored(s - stride_, o1)) {
          m1 = stored(s - 2 * stride_, o2) ? (3.0 * p1 - 4.0 * o1 + o2) / (2.0 * d) : (p1 - o1) / d;
        }
        if (stored(u + stride_, o1)) {
          m2 =
              stored(u + 2 * stride_, o2) ? (-3.0 * p2 + 4.0 * o1 - o2) / (2.0 * d) : (o1 - p2) / d;
        }
        const double w2 = w * w;
        const double w3 = w2 * w;
        return (2.0 * w3 - 3.0 * w2 + 1.0) * p1 + (w3 - 2.0 * w2 + w) * h * m1 +
               (-2.0 * w3 + 3.0 * w2) * p2 + (w3 - w2) * h * m2;
      }
      return lateral_[slot];
    }
  }
  return initial_;
}

namespace {

/// The points of the extrapolating parabola: the measured steps of the newest ~20 mm of path at
/// the cruise speed, 0 (the slope alone) where fewer than 5 fall in it.
std::size_t extrapolation_points(double speed_mps, std::chrono::nanoseconds step) {
  const double step_m = speed_mps * static_cast<double>(step.count()) * 1e-9;
  if (!(step_m > 0.0)) {
    return 0;
  }
  const auto n = static_cast<std::size_t>(std::floor(0.02 / step_m)) + 1;
  return n >= 5 ? std::min(n, DesiredLateral::kMaxFitPoints) : 0;
}

/// Lateral position at along-track @p s from the valid points (ordered along the line), linear
/// between the two valid neighbours of point @p i that bracket s (or the nearest pair).
double interpolate_lateral(const std::array<Vec3, kMaxLookahead + 1>& p,
                           const std::array<bool, kMaxLookahead + 1>& ok, std::size_t count,
                           std::size_t i, double s) noexcept {
  auto neighbour = [&](std::size_t from, int dir) -> std::ptrdiff_t {
    for (auto j = static_cast<std::ptrdiff_t>(from) + dir;
         j >= 0 && j < static_cast<std::ptrdiff_t>(count); j += dir) {
      if (ok[static_cast<std::size_t>(j)]) {
        return j;
      }
    }
    return -1;
  };
  const bool ahead = s > p[i].x();
  std::ptrdiff_t j = neighbour(i, ahead ? 1 : -1);
  if (j < 0) {
    j = neighbour(i, ahead ? -1 : 1);
  }
  if (j < 0) {
    return p[i].y();
  }
  const Vec3& a = p[i];
  const Vec3& b = p[static_cast<std::size_t>(j)];
  if (std::abs(b.x() - a.x()) < 1e-9) {
    return a.y();
  }
  return a.y() + (b.y() - a.y()) * (s - a.x()) / (b.x() - a.x());
}

}  // namespace

UpperLevel::UpperLevel(const ReferencePath& path, const CameraModule& camera,
                       const UpperLevelConfig& config, std::chrono::nanoseconds period)
    : path_(path),
      camera_(camera),
      config_(config),
      period_(period),
      desired_(config.stride,
               extrapolation_points(
                   path.config().speed_mps,
                   period * static_cast<std::int64_t>(std::max<std::size_t>(config.stride, 1)))),
      tcp_to_flange_(camera.mount().flange_to_tcp.inverse()) {}

double UpperLevel::along_rt(std::int64_t step) const noexcept {
  return path_.along_rt(step * period_);
}

void UpperLevel::plan_rt(std::int64_t j, const Pose& camera, const CalibrationParams& params,
                         LookaheadRows& rows) const noexcept {
  rows.count = std::min(config_.lookahead_steps, kMaxLookahead) + 1;
  const Pose& work = path_.config().work_frame;
  const auto stride = static_cast<std::int64_t>(std::max<std::size_t>(config_.stride, 1));
  for (std::size_t i = 0; i < rows.count; ++i) {
    const std::int64_t l = j + static_cast<std::int64_t>(i) * stride;
    const Vec3 on_plane = work * Vec3(along_rt(l), desired_.get_rt(l), 0.0);
    double xi = 0.0;
    double eta = 0.0;
    rows.valid[i] = camera_.project_rt(camera, on_plane, params, xi, eta);
    rows.xi[i] = xi;
    rows.eta[i] = eta;
  }
}

std::size_t UpperLevel::update_rt(std::int64_t j, const Pose& camera, const LookaheadRows& rows,
                                  const CalibrationParams& params) noexcept {
  std::array<Vec3, kMaxLookahead + 1> points;
  std::array<bool, kMaxLookahead + 1> ok{};
  std::size_t n_ok = 0;
  for (std::size_t i = 0; i < rows.count; ++i) {
    ok[i] =
        rows.valid[i] && camera_.line_point_rt(camera, rows.xi[i], rows.eta[i], params, points[i]);
    n_ok += ok[i] ? 1 : 0;
  }
  const int degree = config_.smoothing_degree;
  constexpr int kMaxDegree = 3;
  Eigen::Matrix<double, kMaxDegree + 1, 1> coeff = Eigen::Matrix<double, kMaxDegree + 1, 1>::Zero();
  const bool smooth = degree >= 0 && n_ok >= 2 * static_cast<std::size_t>(degree + 1);
  double s0 = 0.0;
  if (smooth) {
    const Eigen::Index m = static_cast<Eigen::Index>(degree) + 1;
    Eigen::Matrix<double, kMaxDegree + 1, kMaxDegree + 1> ata =
        Eigen::Matrix<double, kMaxDegree + 1, kMaxDegree + 1>::Zero();
    Eigen::Matrix<double, kMaxDegree + 1, 1> atb = Eigen::Matrix<double, kMaxDegree + 1, 1>::Zero();
    s0 = along_rt(j);
    for (std::size_t i = 0; i < rows.count; ++i) {
      if (!ok[i]) {
        continue;
      }
      Eigen::Matrix<double, kMaxDegree + 1, 1> basis =
          Eigen::Matrix<double, kMaxDegree + 1, 1>::Zero();
      double p = 1.0;
      const double ds = (points[i].x() - s0) * 10.0;  // decimetres keep the normal matrix tame
      for (Eigen::Index d = 0; d < m; ++d) {
        basis[d] = p;
        p *= ds;
      }
      ata += basis * basis.transpose();
      atb += basis * points[i].y();
    }
    for (Eigen::Index d = m; d <= kMaxDegree; ++d) {
      ata(d, d) = 1.0;
    }
    coeff = ata.ldlt().solve(atb);
  }
  std::size_t updated = 0;
  const auto stride = static_cast<std::int64_t>(std::max<std::size_t>(config_.stride, 1));
  for (std::size_t i = 0; i < rows.count; ++i) {
    if (!ok[i]) {
      continue;
    }
    const std::int64_t l = j + static_cast<std::int64_t>(i) * stride;
    // eq. 1: x_d(k+i) = x_s(k+i), lateral component. The row of step k+i was chosen from the
    // reference (eq. 8), but with corrected time, rotation and scale the point seen lies a little
    // before or behind along(k+i): take the line's lateral position at along(k+i) from the
    // measured points on either side.
    double lateral = interpolate_lateral(points, ok, rows.count, i, along_rt(l));
    if (smooth) {
      const double ds = (along_rt(l) - s0) * 10.0;
      lateral = 0.0;
      double p = 1.0;
      for (int d = 0; d <= degree; ++d) {
        lateral += coeff[d] * p;
        p *= ds;
      }
    }
    desired_.add_rt(l, lateral, config_.fusion);
    ++updated;
  }
  return updated;
}

Pose UpperLevel::desired_flange_rt(std::int64_t step) const noexcept {
  Pose camera_like = Pose::Identity();
  // The TCP shares the camera's reference orientation; its frame is the flange's times
  // flange_to_tcp, so the flange pose follows by removing that transform.
  const Mat3 tcp_rotation = path_.camera_orientation() *
                            camera_.mount().flange_to_camera.linear().transpose() *
                            camera_.mount().flange_to_tcp.linear();
  camera_like.linear() = tcp_rotation;
  camera_like.translation() = path_.tcp_position_rt(along_rt(step), desired_.get_rt(step));
  return camera_like * tcp_to_flange_;
}

}  // namespace linetrack::control
