#include "linetrack/control/upper_level.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

#include "frame_fit.hpp"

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

/// The points of the extrapolating parabola: the measured points of the newest ~20 mm of path on
/// the grid of @p step_m, at least 3 (on the 50 Hz cell's 14 mm grid: 28 mm). The newest two's
/// slope alone (tried: 3 frames lost at 14 places along the shipped line) left up to 13 mm of path
/// error where a tight bend began during the loss, the parabola 0.8 mm; more points (42, 56 mm)
/// carried an earlier bend's curvature past an inflection (up to 3.5 mm).
std::size_t extrapolation_points(double step_m) {
  if (!(step_m > 0.0)) {
    return 0;
  }
  const auto n = static_cast<std::size_t>(std::floor(0.02 / step_m)) + 1;
  return std::clamp<std::size_t>(n, 3, DesiredLateral::kMaxFitPoints);
}

/// One camera step at the cruise speed (a floor keeps a degenerate config finite).
double grid_step(const ReferencePath& path, double speed, std::chrono::nanoseconds period,
                 std::size_t stride) {
  const double v = speed > 0.0 ? std::min(speed, path.peak_speed_mps()) : path.peak_speed_mps();
  const double step_m = v * static_cast<double>(period.count()) * 1e-9 *
                        static_cast<double>(std::max<std::size_t>(stride, 1));
  return std::max(step_m, 1e-6);
}

/// The grid's point 0: at or before the path's start, in phase with the cruise's steps (there a
/// row's planned position is a grid point: no interpolation between grid and steps).
double grid_origin(const ReferencePath& path, double step_m) {
  const double c0 = path.cruise_origin_m();
  const double start = path.config().start_m;
  return c0 + std::floor((start - c0) / step_m) * step_m;
}

/// Lateral position at along-track @p s from the valid points (ordered along the line): the
/// cubic through the two valid neighbours of point @p i that bracket s and the next valid one
/// beyond each (Lagrange; its error falls with the fourth power of the spacing: a grid point
/// half a row from the rows on a 140 mm bend at 14 mm rows is off by some 0.17 mm linearly),
/// fewer where the frame has no more (or the next one lies beyond a hole: a cubic across it
/// would swing), linear between the nearest pair at least.
double interpolate_lateral(const std::array<Vec3, kMaxLookahead + 1>& p,
                           const std::array<bool, kMaxLookahead + 1>& ok, std::size_t count,
                           std::size_t i, double s) noexcept {
  // The next valid point in direction @p dir at least kMinSeparationM along the line from
  // point @p from (rows planned for one place, where the path ends, measure it a few um apart:
  // through such a pair the interpolating polynomial would swing far).
  constexpr double kMinSeparationM = 1e-4;
  auto neighbour = [&](std::ptrdiff_t from, int dir) -> std::ptrdiff_t {
    for (std::ptrdiff_t j = from + dir; j >= 0 && j < static_cast<std::ptrdiff_t>(count);
         j += dir) {
      if (ok[static_cast<std::size_t>(j)] &&
          std::abs(p[static_cast<std::size_t>(j)].x() - p[static_cast<std::size_t>(from)].x()) >=
              kMinSeparationM) {
        return j;
      }
    }
    return -1;
  };
  const auto at = static_cast<std::ptrdiff_t>(i);
  const bool ahead = s > p[i].x();
  std::ptrdiff_t lo = ahead ? at : neighbour(at, -1);
  std::ptrdiff_t hi = ahead ? neighbour(at, 1) : at;
  if (lo < 0 || hi < 0) {
    // No bracket: the nearest pair on the side that has one.
    const std::ptrdiff_t other = neighbour(at, ahead ? -1 : 1);
    if (other < 0) {
      return p[i].y();
    }
    lo = std::min(at, other);
    hi = std::max(at, other);
  }
  const double width =
      std::abs(p[static_cast<std::size_t>(hi)].x() - p[static_cast<std::size_t>(lo)].x());
  if (width < kMinSeparationM) {
    return p[i].y();
  }
  std::array<std::ptrdiff_t, 4> use{};
  std::size_t n = 0;
  const std::ptrdiff_t before = neighbour(lo, -1);
  const std::ptrdiff_t after = neighbour(hi, 1);
  auto near = [&](std::ptrdiff_t j, std::ptrdiff_t end) {
    return j >= 0 && std::abs(p[static_cast<std::size_t>(j)].x() -
                              p[static_cast<std::size_t>(end)].x()) <= 1.5 * width;
  };
  if (near(before, lo)) {
    use[n++] = before;
  }
  use[n++] = lo;
  use[n++] = hi;
  if (near(after, hi)) {
    use[n++] = after;
  }
  double y = 0.0;
  for (std::size_t m = 0; m < n; ++m) {
    const Vec3& pm = p[static_cast<std::size_t>(use[m])];
    double w = 1.0;
    for (std::size_t o = 0; o < n; ++o) {
      if (o != m) {
        const Vec3& po = p[static_cast<std::size_t>(use[o])];
        const double d = pm.x() - po.x();
        if (std::abs(d) < kMinSeparationM) {
          return p[i].y();
        }
        w *= (s - po.x()) / d;
      }
    }
    y += w * pm.y();
  }
  return y;
}

}  // namespace

UpperLevel::UpperLevel(const ReferencePath& path, const CameraModule& camera,
                       const UpperLevelConfig& config, std::chrono::nanoseconds period)
    : path_(path),
      camera_(camera),
      config_(config),
      period_(period),
      grid_step_(grid_step(path, config.grid_speed_mps, period, config.stride)),
      desired_(1, extrapolation_points(grid_step_)),
      tcp_to_flange_(camera.mount().flange_to_tcp.inverse()) {
  grid_origin_ = grid_origin(path, grid_step_);
}

double UpperLevel::along_rt(std::int64_t step) const noexcept {
  return plan_ != nullptr ? plan_->along_rt(step) : path_.along_rt(step * period_);
}

double UpperLevel::row_along_rt(std::int64_t j, std::size_t i) const noexcept {
  const auto stride = static_cast<std::int64_t>(std::max<std::size_t>(config_.stride, 1));
  const double at_step = along_rt(j + static_cast<std::int64_t>(i) * stride);
  if (plan_ == nullptr) {
    // The fixed profile: eq. 8 as it stands (its steps bunch only in the start and stop ramps;
    // spread there, a rotation left uncorrected tilts the far rows' points at the start, 15 mrad
    // x 86 mm: the linear arm on a textured plane then needed the limiter, 20 setpoints).
    return at_step;
  }
  // Where the plan is slower than the programmed speed (the start and stop, time scaling) its
  // steps bunch: the rows keep at least the grid's spacing, and so see as far ahead as at the
  // programmed speed (a 40 mm cover or a glint then blinds some rows of a frame, not all; at
  // 2 mm/s every row looked at the same millimetre). Never farther: at the programmed speed the
  // two agree.
  if (config_.rows_on_grid) {
    // Time scaling's rows on the grid (vision.time_scaling_rows): one grid step apart from the
    // current position, whatever the plan's steps do.
    return std::min(along_rt(j) + static_cast<double>(i) * grid_step_,
                    std::max(along_rt(j), path_.config().end_m));
  }
  return std::min(std::max(at_step, along_rt(j) + static_cast<double>(i) * grid_step_),
                  std::max(at_step, path_.config().end_m));
}

double UpperLevel::lateral_at_rt(double along) const noexcept {
  const double u = (along - grid_origin_) / grid_step_;
  const double g0 = std::floor(u);
  const double w = u - g0;
  const auto g = static_cast<std::int64_t>(g0);
  const double p1 = desired_.get_rt(g);
  if (w == 0.0) {
    return p1;
  }
  const double p0 = desired_.get_rt(g - 1);
  const double p2 = desired_.get_rt(g + 1);
  const double p3 = desired_.get_rt(g + 2);
  // Catmull-Rom: its error on a bend falls with the fourth power of the spacing (linear: the
  // square; 0.17 mm mid chord on a 140 mm bend at 14 mm spacing).
  return 0.5 * (2.0 * p1 + (p2 - p0) * w + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * w * w +
                (3.0 * p1 - p0 - 3.0 * p2 + p3) * w * w * w);
}

void UpperLevel::plan_rt(std::int64_t j, const Pose& camera, const CalibrationParams& params,
                         LookaheadRows& rows) const noexcept {
  rows.count = std::min(config_.lookahead_steps, kMaxLookahead) + 1;
  const Pose& work = path_.config().work_frame;
  for (std::size_t i = 0; i < rows.count; ++i) {
    const double along = row_along_rt(j, i);
    const Vec3 on_plane = work * Vec3(along, lateral_at_rt(along), 0.0);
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
  // The frame's polynomial (control.smoothing_degree) or, on rows one grid step apart, its local
  // fit (smoothing_halfwidth_m); none where the points are too few or do not spread along the
  // line (frame_fit.hpp). Not on rows at the fixed profile's steps: 2.8 mm (sim-fast) or 14 mm
  // (sim-paper) apart at 0.7 m/s a window rarely holds six, and where they bunch (the start and
  // stop ramps) a local fit let a textured plane's roughness through (the linear arm's
  // feedforward then needed the limiter 3 to 10 times).
  FrameFit fit;
  const double halfwidth = config_.rows_on_grid ? config_.smoothing_halfwidth_m : 0.0;
  const bool smooth = (config_.smoothing_degree >= 0 || halfwidth > 0.0) &&
                      fit.fit_rt(std::span<const Vec3>(points.data(), rows.count),
                                 std::span<const bool>(ok.data(), rows.count),
                                 config_.smoothing_degree, along_rt(j), halfwidth);
  // Each row's measurement goes to the grid point nearest to where it was planned (eq. 8 from
  // the plan's along-track position of its step); where the plan is slower than the programmed
  // speed several rows share a point, and the row nearest to it gives it.
  std::size_t updated = 0;
  // How far beyond its measured points a frame gives grid points: half a step where the points
  // spread over one at least (the interpolation then extrapolates from neighbours), else only
  // the point where they are.
  const double margin = x_hi - x_lo >= grid_step_ ? 0.5 * grid_step_ : 2e-4;
  std::size_t i = 0;
  while (i < rows.count) {
    const double planned = row_along_rt(j, i);
    const std::int64_t g = std::llround((planned - grid_origin_) / grid_step_);
    const double at = grid_along(g);
    std::size_t nearest = i;
    double nearest_d = std::abs(planned - at);
    std::size_t next = i + 1;
    for (; next < rows.count; ++next) {
      const double a = row_along_rt(j, next);
      if (std::llround((a - grid_origin_) / grid_step_) != g) {
        break;
      }
      if (std::abs(a - at) < nearest_d) {
        nearest = next;
        nearest_d = std::abs(a - at);
      }
    }
    i = next;
    if (g < 0) {
      continue;  // before the path's start: nothing the loop will ask for
    }
    if (n_ok > 0 && (at < x_lo - margin || at > x_hi + margin)) {
      // Beyond the frame's measured points: not this frame's to say. Where the path ends every
      // row sees its end point, and the grid point nearest to it lies up to half a step away;
      // given the end point's lateral, 7 mm from it on the shipped line's slope at 1.35 m, it put
      // a 3 mm step into the desired path (sim-paper, time scaling: 2 limited setpoints, 5 mm).
      continue;
    }
    if (!ok[nearest]) {
      if (smooth && nearest > first_ok && nearest < last_ok) {
        // A refused row between measured ones (a crossing cable, a glint, a cover): the frame's
        // own polynomial, not a bridge between what other frames saw on either side. Those
        // disagree a little where the calibration is off (a rotation uncorrected tilts each
        // frame's points about the image centre) and the bridge then kinks; the feedforward
        // amplifies the kink into accelerations beyond the limits (sim-fast, Table 1's
        // time+scale row, the -35 degree crossing: 7.2 mm max path error bridged, 3.9 filled;
        // the 35 mm cover at 0.52 m with the paper's errors calibrated: 0.94 -> 0.078 mm).
        double lateral = 0.0;
        if (fit.at_rt(at, lateral)) {
          desired_.add_rt(g, lateral, config_.fusion);
        }
      }
      continue;
    }
    // eq. 1: x_d(k+i) = x_s(k+i), lateral component. The row of step k+i was chosen from the
    // reference (eq. 8), but with corrected time, rotation and scale the point seen lies a little
    // before or behind along(k+i), and the grid point a little from that: take the line's
    // lateral position at the grid point from the measured points on either side.
    double lateral = 0.0;
    if (!smooth || !fit.at_rt(at, lateral)) {
      lateral = interpolate_lateral(points, ok, rows.count, nearest, at);
    }
    desired_.add_rt(g, lateral, config_.fusion);
    ++updated;
  }
  return updated;
}

Pose UpperLevel::flange_at_rt(double along) const noexcept {
  Pose camera_like = Pose::Identity();
  // The TCP shares the camera's reference orientation; its frame is the flange's times
  // flange_to_tcp, so the flange pose follows by removing that transform.
  const Mat3 tcp_rotation = path_.camera_orientation() *
                            camera_.mount().flange_to_camera.linear().transpose() *
                            camera_.mount().flange_to_tcp.linear();
  camera_like.linear() = tcp_rotation;
  camera_like.translation() = path_.tcp_position_rt(along, lateral_at_rt(along));
  return camera_like * tcp_to_flange_;
}

}  // namespace linetrack::control
