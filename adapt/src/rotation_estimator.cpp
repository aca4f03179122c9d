#include "linetrack/adapt/rotation_estimator.hpp"

#include <algorithm>
#include <cmath>

namespace linetrack::adapt {

RotationEstimator::RotationEstimator(const control::CameraModule& camera,
                                     const RotationConfig& config)
    : camera_(camera), config_(config) {
  values_.reserve(config_.window);
  value_frames_.reserve(config_.window);
}

double RotationEstimator::mismatch(const FrameRecord& k, std::size_t i, const FrameRecord& l,
                                   const control::CalibrationParams& p, bool& ok) const {
  ok = false;
  // The point of step l where the middle row of frame l sees the line (work frame).
  control::Vec3 pl;
  if (!camera_.line_point_rt(l.camera, l.rows.xi[0], l.rows.eta[0], p, pl)) {
    return 0.0;
  }
  // Frame k's rows around look-ahead i, as work-plane points: the line seen from camera k.
  // The three valid rows nearest i (at the far border: the last three), so the rows with the
  // longest baseline also give equations.
  std::array<control::Vec3, 3> q;
  std::size_t n = 0;
  const std::size_t lo = i >= 1 ? i - 1 : 0;
  for (std::size_t j = lo; j < k.rows.count && n < 3; ++j) {
    if (k.rows.valid[j] && camera_.line_point_rt(k.camera, k.rows.xi[j], k.rows.eta[j], p, q[n])) {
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
                                   const control::CalibrationParams& current, double& delta) const {
  if (i >= k.rows.count || l.rows.count == 0 || !l.rows.valid[0]) {
    return false;
  }
  // eqs. 13/15: both images must give the same position of line point l. With dk and dm
  // compensated in the camera module the only unknown left is dalpha; the equation is
  // linearised about the current estimate (exact geometry, numerical derivative) and solved.
  bool ok0 = false;
  bool ok1 = false;
  const double d0 = mismatch(k, i, l, current, ok0);
  control::CalibrationParams shifted = current;
  constexpr double kEps = 1e-4;
  shifted.optical_axis_rotation_rad += kEps;
  const double d1 = mismatch(k, i, l, shifted, ok1);
  if (!ok0 || !ok1) {
    return false;
  }
  const double slope = (d1 - d0) / kEps;  // m per rad: ~ the distance ahead in frame k
  if (std::abs(slope) < config_.min_baseline_m) {
    return false;
  }
  delta = -d0 / slope;
  return std::isfinite(delta);
}

void RotationEstimator::add_frame(const FrameRecord& f, const control::CalibrationParams& current) {
  const std::size_t n = frames_.size();
  // Values are gated against the running median once there is one, before that against the
  // parameter in use.
  const double estimate_now = values_.size() >= config_.min_equations
                                  ? estimate().rotation_rad
                                  : current.optical_axis_rotation_rad;
  for (std::size_t i = 1; i < n; ++i) {
    const std::int64_t k_step = f.step - static_cast<std::int64_t>(i);
    if (k_step < 0) {
      break;
    }
    const std::size_t slot = static_cast<std::size_t>(k_step) % n;
    if (!present_[slot] || frames_[slot].step != k_step) {
      continue;
    }
    double delta = 0.0;
    if (!solve_eq15(frames_[slot], i, f, current, delta)) {
      continue;
    }
    const double value = current.optical_axis_rotation_rad + delta;
    if (std::abs(value - estimate_now) > config_.outlier_gate_rad) {
      ++rejected_;
      continue;
    }
    if (values_.size() < config_.window) {
      values_.push_back(value);
      value_frames_.push_back(f.step);
    } else {
      values_[next_] = value;
      value_frames_[next_] = f.step;
      next_ = (next_ + 1) % config_.window;
    }
  }
  const std::size_t slot = static_cast<std::size_t>(f.step) % n;
  frames_[slot] = f;
  present_[slot] = true;
}

RotationEstimate RotationEstimator::estimate() const {
  RotationEstimate e;
  e.equations = values_.size();
  e.rejected = rejected_;
  if (values_.empty()) {
    return e;
  }
  std::vector<double> v = values_;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  e.rotation_rad = *mid;
  for (double& x : v) {
    x = std::abs(x - e.rotation_rad);
  }
  std::nth_element(v.begin(), mid, v.end());
  // Efficiency of the median: its standard error is ~1.25 sigma / sqrt(n). The values of one
  // frame l share its middle-row measurement (and neighbouring frames share rows), so they are
  // not independent: n counts the frames that contributed, not the equations.
  std::vector<std::int64_t> frames = value_frames_;
  std::sort(frames.begin(), frames.end());
  const auto distinct =
      static_cast<double>(std::distance(frames.begin(), std::unique(frames.begin(), frames.end())));
  e.se_rad = 1.25 * 1.4826 * *mid / std::sqrt(std::max(1.0, distinct));
  e.accepted = e.equations >= config_.min_equations && e.se_rad <= config_.max_se_rad;
  return e;
}

}  // namespace linetrack::adapt
