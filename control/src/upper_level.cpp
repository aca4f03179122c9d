#include "linetrack/control/upper_level.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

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

DesiredLateral::SideFit DesiredLateral::fit_side_rt(std::int64_t end, std::int64_t dir,
                                                    std::size_t want) const noexcept {
  std::array<double, kMaxFitPoints> t{};
  std::array<double, kMaxFitPoints> y{};
  std::size_t n = 0;
  want = std::min(want, kMaxFitPoints);
  const auto reach = static_cast<std::int64_t>(want + kMaxSkippedSteps);
  SideFit fit;
  for (std::int64_t k = 0; k < reach && n < want; ++k) {
    const std::int64_t at = end + dir * k * stride_;
    if (at < 0 || at > newest_) {
      break;
    }
    const auto slot = static_cast<std::size_t>(at) % kCapacity;
    if (step_[slot] == at) {
      t[n] = static_cast<double>(dir * k);
      y[n] = lateral_[slot];
      fit.span = k + 1;
      ++n;
    }
  }
  fit.points = n;
  fit.value = y[0];
  if (n == 2) {
    fit.slope = (y[1] - y[0]) / t[1];
  } else if (n >= 3) {
    // Least squares y = a + b u + c u^2 in u = t - mean(t) (centred: a tame normal matrix),
    // evaluated at t = 0.
    double tm = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      tm += t[i];
    }
    tm /= static_cast<double>(n);
    Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
    Eigen::Vector3d atb = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < n; ++i) {
      const double u = t[i] - tm;
      const Eigen::Vector3d basis(1.0, u, u * u);
      ata += basis * basis.transpose();
      atb += basis * y[i];
    }
    const Eigen::Vector3d abc = ata.ldlt().solve(atb);
    const double u0 = -tm;
    fit.value = abc[0] + abc[1] * u0 + abc[2] * u0 * u0;
    fit.slope = abc[1] + 2.0 * abc[2] * u0;
    fit.curvature = 2.0 * abc[2];
  }
  return fit;
}

double DesiredLateral::get_rt(std::int64_t step) const noexcept {
  if (newest_ < 0) {
    return initial_;
  }
  if (step > newest_) {
    // Beyond the newest measured step (frames lost, rows outside the image or over a cover):
    // the line is continued, not held flat; holding would bend the future path the feedforward
    // already acts on, and the arm would have to catch up when frames come back. Along the
    // least-squares parabola through the newest fit_points_ measured steps of the grid where the
    // setup asked for one (about 20 mm of path, extrapolation_points), for as many strides as
    // they span, straight on along its slope beyond; else (or with fewer measured) along the
    // newest two's slope. The points skip steps a frame refused (a glint, a crossing cable): a
    // refused step just before the newest must not turn the continuation into a hold (3 lost
    // frames right after a crossing on the shipped 50 Hz cell: 2.4 mm of path error held, 0.8
    // continued).
    const SideFit fit = fit_side_rt(newest_, -1, std::max<std::size_t>(fit_points_, 2));
    const double x = static_cast<double>(step - newest_) / static_cast<double>(stride_);
    if (fit_points_ >= 3 && fit.points == fit_points_) {
      // Along the parabola for as many strides as its points cover, straight on beyond.
      const double h = std::min(x, static_cast<double>(fit.span));
      const double slope_h = fit.slope + fit.curvature * h;
      return fit.value + fit.slope * h + 0.5 * fit.curvature * h * h + slope_h * (x - h);
    }
    if (fit.points >= 2) {
      return fit.value + x * fit.slope;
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
        // Each side's slope from its own steps: second order (the parabola through three:
        // exact on a parabola), first order from two, else the chord. (Tried: the quintic
        // through both sides' curvature too, from the parabola of the newest 20 mm on each
        // side: on sim-fast, 4 cm covered at 20 places, the worst path error 5.9 -> 4.7 mm, on
        // sim-paper 1.19 -> 1.23 mm; from three steps each, sim-fast's noise made it 9.0 mm.
        // Not kept: where it matters the limiter engages, see docs/cameras.md.)
        const SideFit near = fit_side_rt(s, -1, 3);
        const SideFit far = fit_side_rt(u, 1, 3);
        const auto d = static_cast<double>(stride_);  // the fits are per stride, h in steps
        const double chord = (p2 - p1) / h;
        const double m1 = near.points >= 2 ? near.slope / d : chord;
        const double m2 = far.points >= 2 ? far.slope / d : chord;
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
/// the cruise speed, at least 3 (on the 50 Hz cell's 14 mm grid: 28 mm). The newest two's slope
/// alone (tried: 3 frames lost at 14 places along the shipped line) left up to 13 mm of path error
/// where a tight bend began during the loss, the parabola 0.8 mm; more points (42, 56 mm) carried
/// an earlier bend's curvature past an inflection (up to 3.5 mm).
std::size_t extrapolation_points(double speed_mps, std::chrono::nanoseconds step) {
  const double step_m = speed_mps * static_cast<double>(step.count()) * 1e-9;
  if (!(step_m > 0.0)) {
    return 0;
  }
  const auto n = static_cast<std::size_t>(std::floor(0.02 / step_m)) + 1;
  return std::clamp<std::size_t>(n, 3, DesiredLateral::kMaxFitPoints);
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
  double x_lo = std::numeric_limits<double>::infinity();
  double x_hi = -std::numeric_limits<double>::infinity();
  std::size_t first_ok = rows.count;
  std::size_t last_ok = 0;
  for (std::size_t i = 0; i < rows.count; ++i) {
    if (ok[i]) {
      x_lo = std::min(x_lo, points[i].x());
      x_hi = std::max(x_hi, points[i].x());
      first_ok = std::min(first_ok, i);
      last_ok = i;
    }
  }
  // The fit needs its points spread along the line: where the path ends the look-ahead rows all
  // look at its end point, the normal matrix is singular and the polynomial anything (seen: the
  // desired joints jumping at 100x the acceleration limit on sim-fast once the path had ended).
  const bool smooth = degree >= 0 && n_ok >= 2 * static_cast<std::size_t>(degree + 1) &&
                      x_hi - x_lo >= kMinSmoothingSpanM;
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
  auto fitted = [&](std::int64_t l) {
    const double ds = (along_rt(l) - s0) * 10.0;
    double lateral = 0.0;
    double p = 1.0;
    for (int d = 0; d <= degree; ++d) {
      lateral += coeff[d] * p;
      p *= ds;
    }
    return lateral;
  };
  std::size_t updated = 0;
  const auto stride = static_cast<std::int64_t>(std::max<std::size_t>(config_.stride, 1));
  for (std::size_t i = 0; i < rows.count; ++i) {
    const std::int64_t l = j + static_cast<std::int64_t>(i) * stride;
    if (!ok[i]) {
      if (smooth && i > first_ok && i < last_ok) {
        // A refused row between measured ones (a crossing cable, a glint, a cover): the frame's
        // own polynomial, not a bridge between what other frames saw on either side. Those
        // disagree a little where the calibration is off (a rotation uncorrected tilts each
        // frame's points about the image centre) and the bridge then kinks; the feedforward
        // amplifies the kink into accelerations beyond the limits (sim-fast, Table 1's
        // time+scale row, the -35 degree crossing: 7.2 mm max path error bridged, 3.9 filled;
        // the 35 mm cover at 0.52 m with the paper's errors calibrated: 0.94 -> 0.078 mm).
        desired_.add_rt(l, fitted(l), config_.fusion);
      }
      continue;
    }
    // eq. 1: x_d(k+i) = x_s(k+i), lateral component. The row of step k+i was chosen from the
    // reference (eq. 8), but with corrected time, rotation and scale the point seen lies a little
    // before or behind along(k+i): take the line's lateral position at along(k+i) from the
    // measured points on either side.
    const double lateral =
        smooth ? fitted(l) : interpolate_lateral(points, ok, rows.count, i, along_rt(l));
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
