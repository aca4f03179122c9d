#include "linetrack/adapt/rotation_estimator.hpp"

#include <algorithm>
#include <cmath>

namespace linetrack::adapt {

RotationEstimator::RotationEstimator(const control::CameraModule& camera,
                                     const RotationConfig& config)
    : camera_(camera), config_(config) {
  equations_.reserve(config_.window);
}

double RotationEstimator::mismatch(const control::Pose& camera_k, const FrameRecord& k,
                                   std::size_t i, const control::Pose& camera_l,
                                   const FrameRecord& l, const control::CalibrationParams& p,
                                   bool& ok) const {
  ok = false;
  // The point of step l where the middle row of frame l sees the line (work frame).
  control::Vec3 pl;
  if (!camera_.line_point_rt(camera_l, l.rows.xi[0], l.rows.eta[0], p, pl)) {
    return 0.0;
  }
  // Frame k's rows around look-ahead i, as work-plane points: the line seen from camera k.
  // The three valid rows nearest i (at the far border: the last three), so the rows with the
  // longest baseline also give equations.
  std::array<control::Vec3, 3> q;
  std::size_t n = 0;
  const std::size_t lo = i >= 1 ? i - 1 : 0;
  for (std::size_t j = lo; j < k.rows.count && n < 3; ++j) {
    if (k.rows.valid[j] && camera_.line_point_rt(camera_k, k.rows.xi[j], k.rows.eta[j], p, q[n])) {
      ++n;
    }
  }
  if (n < 3) {
    return 0.0;
  }
  // The middle row of frame l need not see exactly the point frame k measured for step l (the
  // camera is not exactly where the reference was): compare at the same along-track position,
  // the lateral of frame k's line there by a quadratic through three rows.
  const double x = pl.x();
  if (x < std::min({q[0].x(), q[1].x(), q[2].x()}) - 0.5 * std::abs(q[2].x() - q[0].x()) ||
      x > std::max({q[0].x(), q[1].x(), q[2].x()}) + 0.5 * std::abs(q[2].x() - q[0].x())) {
    return 0.0;
  }
  double y = 0.0;
  for (std::size_t m = 0; m < 3; ++m) {
    double w = 1.0;
    for (std::size_t o = 0; o < 3; ++o) {
      if (o != m) {
        if (std::abs(q[m].x() - q[o].x()) < 1e-6) {
          return 0.0;
        }
        w *= (x - q[o].x()) / (q[m].x() - q[o].x());
      }
    }
    y += w * q[m].y();
  }
  ok = std::isfinite(y) && std::isfinite(pl.y());
  return y - pl.y();
}

bool RotationEstimator::solve_eq15(const FrameRecord& k, std::size_t i, const FrameRecord& l,
                                   const control::CalibrationParams& current,
                                   RotationEquation& eq) const {
  if (i >= k.rows.count || l.rows.count == 0 || !l.rows.valid[0]) {
    return false;
  }
  // eqs. 13/15: both images must give the same position of line point l. The equation is
  // linearised about the calibration in use (exact geometry, numerical derivatives) in dalpha
  // and in the time offset: d0 + s_alpha dalpha + s_dk ddk = 0.
  bool ok0 = false;
  bool ok1 = false;
  bool ok2 = false;
  const double d0 = mismatch(k.camera, k, i, l.camera, l, current, ok0);
  control::CalibrationParams shifted = current;
  constexpr double kEps = 1e-4;
  shifted.optical_axis_rotation_rad += kEps;
  const double d1 = mismatch(k.camera, k, i, l.camera, l, shifted, ok1);
  const double d2 = mismatch(k.camera_later, k, i, l.camera_later, l, current, ok2);
  if (!ok0 || !ok1 || !ok2) {
    return false;
  }
  const double slope = (d1 - d0) / kEps;  // m per rad: ~ the distance ahead in frame k
  if (std::abs(slope) < config_.min_baseline_m) {
    return false;
  }
  const double slope_dk = (d2 - d0) / kTimeOffsetProbeS;
  eq.value_rad = current.optical_axis_rotation_rad - d0 / slope;
  // d0 + s_alpha (alpha - alpha0) + s_dk (dk - dk0) = 0: value = alpha + (s_dk / s_alpha)(dk - dk0)
  eq.slope_rad_per_s = slope_dk / slope;
  eq.time_offset_s = current.time_offset_s;
  return std::isfinite(eq.value_rad) && std::isfinite(eq.slope_rad_per_s);
}

void RotationEstimator::add_frame(const FrameRecord& f, const control::CalibrationParams& current) {
  const std::size_t n = frames_.size();
  // Equations are gated against the fit once there is one (refreshed every few frames, the fit
  // costs the whole window), before that against the parameter in use.
  if (equations_.size() >= config_.min_equations &&
      (++frames_since_fit_ >= kRefitFrames || !have_fit_)) {
    gate_fit_ = estimate();
    have_fit_ = true;
    frames_since_fit_ = 0;
  }
  const auto stride = static_cast<std::int64_t>(std::max<std::size_t>(config_.stride, 1));
  for (std::size_t i = 1; i < n; ++i) {
    const std::int64_t k_step = f.step - static_cast<std::int64_t>(i) * stride;
    if (k_step < 0) {
      break;
    }
    const std::size_t slot = static_cast<std::size_t>(k_step) % n;
    if (!present_[slot] || frames_[slot].step != k_step) {
      continue;
    }
    RotationEquation eq;
    if (!solve_eq15(frames_[slot], i, f, current, eq)) {
      continue;
    }
    eq.frame = f.step;
    const double predicted =
        have_fit_ ? gate_fit_.rotation_rad +
                        eq.slope_rad_per_s * (gate_fit_.time_offset_s - eq.time_offset_s)
                  : current.optical_axis_rotation_rad;
    if (std::abs(eq.value_rad - predicted) > config_.outlier_gate_rad) {
      ++rejected_;
      continue;
    }
    if (equations_.size() < config_.window) {
      equations_.push_back(eq);
    } else {
      equations_[next_] = eq;
      next_ = (next_ + 1) % config_.window;
    }
  }
  const std::size_t slot = static_cast<std::size_t>(f.step) % n;
  frames_[slot] = f;
  present_[slot] = true;
}

RotationEstimate RotationEstimator::estimate() const {
  RotationEstimate e;
  e.equations = equations_.size();
  e.rejected = rejected_;
  if (equations_.empty()) {
    return e;
  }
  const std::size_t n = equations_.size();
  const std::size_t newest = equations_.size() < config_.window || next_ == 0 ? n - 1 : next_ - 1;
  const double tau0 = equations_[newest].time_offset_s;
  // All equations referred to the newest time offset in use: y = dalpha + s * (dk - tau0).
  std::vector<double> y(n);
  std::vector<double> s(n);
  std::vector<std::int64_t> frames(n);
  for (std::size_t j = 0; j < n; ++j) {
    const RotationEquation& q = equations_[j];
    s[j] = q.slope_rad_per_s;
    y[j] = q.value_rad - q.slope_rad_per_s * (tau0 - q.time_offset_s);
    frames[j] = q.frame;
  }
  std::sort(frames.begin(), frames.end());
  const auto distinct =
      static_cast<double>(std::distance(frames.begin(), std::unique(frames.begin(), frames.end())));
  // The equations of one frame share its middle row (and neighbouring frames share rows): the
  // data count as frames, not equations, against the prior and in the standard errors.
  const double dependence = static_cast<double>(n) / std::max(1.0, distinct);
  auto median = [](std::vector<double>& v) {
    const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
    std::nth_element(v.begin(), mid, v.end());
    return *mid;
  };
  std::vector<double> r = y;
  double alpha = median(r);
  double beta = 0.0;
  double scale = 0.0;
  double a00 = 0.0;
  double a01 = 0.0;
  double a11 = 0.0;
  constexpr int kIterations = 6;
  constexpr double kHuber = 1.5;
  for (int it = 0; it < kIterations; ++it) {
    for (std::size_t j = 0; j < n; ++j) {
      r[j] = std::abs(y[j] - alpha - s[j] * beta);
    }
    std::vector<double> abs_r = r;
    scale = std::max(1.4826 * median(abs_r), 1e-7);
    const double c = kHuber * scale;
    const double prior = config_.time_offset_prior_s;
    const double lambda = scale * scale / (prior * prior) * dependence;
    a00 = 0.0;
    a01 = 0.0;
    a11 = lambda;
    double b0 = 0.0;
    double b1 = 0.0;
    for (std::size_t j = 0; j < n; ++j) {
      const double w = r[j] <= c ? 1.0 : c / r[j];
      a00 += w;
      a01 += w * s[j];
      a11 += w * s[j] * s[j];
      b0 += w * y[j];
      b1 += w * s[j] * y[j];
    }
    const double det = a00 * a11 - a01 * a01;
    if (!(det > 0.0)) {
      return e;
    }
    alpha = (a11 * b0 - a01 * b1) / det;
    beta = (a00 * b1 - a01 * b0) / det;
  }
  const double det = a00 * a11 - a01 * a01;
  const double var = scale * scale * dependence;
  e.rotation_rad = alpha;
  e.time_offset_s = tau0 + beta;
  e.se_rad = std::sqrt(var * a11 / det);
  e.se_time_offset_s = std::sqrt(var * a00 / det);
  e.accepted = std::isfinite(alpha) && e.equations >= config_.min_equations &&
               e.se_rad <= config_.max_se_rad;
  return e;
}

}  // namespace linetrack::adapt
