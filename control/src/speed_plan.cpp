#include "linetrack/control/speed_plan.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "linetrack/control/upper_level.hpp"

namespace linetrack::control {
namespace {

// The plan stands at the path's end once within this distance of it at below this speed.
constexpr double kEndReachedM = 1e-4;
constexpr double kEndSpeedMps = 5e-3;

/// The speed at which a joint's velocity and acceleration stay within @p fraction of its limits
/// where the path needs dq/ds = @p dq and d2q/ds2 = @p ddq, leaving room for an along-path
/// acceleration of @p accel (q'' = dq s'' + ddq s'^2).
double joint_speed_limit(const JointVector& dq, const JointVector& ddq, const JointLimits& limits,
                         double fraction, double accel, double cap) noexcept {
  double v = cap;
  for (Eigen::Index i = 0; i < dq.size(); ++i) {
    const double vmax = fraction * limits.velocity_max[i];
    const double amax = fraction * limits.acceleration_max[i];
    if (std::abs(dq[i]) > 1e-12) {
      v = std::min(v, vmax / std::abs(dq[i]));
    }
    // The along-path acceleration takes its share first; a config whose ramps alone need more
    // than the fraction still keeps a tenth for the bends.
    const double room = std::max(amax - std::abs(dq[i]) * accel, 0.1 * amax);
    if (std::abs(ddq[i]) > 1e-12) {
      v = std::min(v, std::sqrt(room / std::abs(ddq[i])));
    }
  }
  return v;
}

}  // namespace

void SpeedEnvelope::update_rt(const SpeedPlanConfig& config, const UpperLevel& upper,
                              const ArmKinematics& kinematics, const JointLimits& limits,
                              const JointVector& seed, double from_along) noexcept {
  spacing_ = config.spacing_m;
  set_speed_ = config.speed_mps;
  end_ = config.end_m;
  brake_ = config.brake_fraction * config.accel_mps2;
  first_ = from_along - spacing_;
  const double seen = std::min(upper.newest_along_rt(), config.end_m + spacing_);
  // At least the three points around from_along (the unseen line's speed needs them), at most
  // what the grid holds.
  std::size_t n = 3;
  if (std::isfinite(seen) && seen > first_ + 2.0 * spacing_) {
    n = std::min<std::size_t>(static_cast<std::size_t>((seen - first_) / spacing_) + 1, kMaxPoints);
  }
  std::array<JointVector, kMaxPoints> q;
  JointVector at = seed;
  for (std::size_t k = 0; k < n; ++k) {
    const Pose flange = upper.flange_at_rt(first_ + static_cast<double>(k) * spacing_);
    if (kinematics.inverse_nearest_rt(flange, at, limits, q[k]) != IkResult::kOk) {
      // Not reachable within the limits: the plan must not go there (the loop's own inverse
      // kinematics would hold the arm). The envelope ends before it, at rest.
      n = k;
      break;
    }
    at = q[k];
  }
  if (n < 3) {
    count_ = 0;
    unseen_ = 0.0;
    return;
  }
  const double h = spacing_;
  JointVector dq = JointVector::Zero();
  JointVector ddq = JointVector::Zero();
  for (std::size_t k = 1; k + 1 < n; ++k) {
    dq = (q[k + 1] - q[k - 1]) / (2.0 * h);
    ddq = (q[k + 1] - 2.0 * q[k] + q[k - 1]) / (h * h);
    limit_[k] = joint_speed_limit(dq, ddq, limits, config.limit_fraction, config.accel_mps2,
                                  config.speed_mps);
  }
  limit_[0] = limit_[1];
  limit_[n - 1] = limit_[n - 2];
  // Beyond the last seen point the line may bend as tightly as min_bend_radius_m: there the
  // joints' lateral direction (a millimetre's offset through the inverse kinematics) times the
  // curvature adds to the straight path's second derivative.
  {
    const double along = first_ + static_cast<double>(n - 1) * spacing_;
    Pose shifted = upper.flange_at_rt(along);
    constexpr double kDelta = 1e-3;
    shifted.translation() += kDelta * upper.lateral_axis();
    JointVector qd;
    double v = 0.0;
    if (kinematics.inverse_nearest_rt(shifted, q[n - 1], limits, qd) == IkResult::kOk) {
      const JointVector lateral = ((qd - q[n - 1]) / kDelta).cwiseAbs();
      const JointVector bend = ddq.cwiseAbs() + lateral / config.min_bend_radius_m;
      v = joint_speed_limit(dq, bend, limits, config.limit_fraction, config.accel_mps2,
                            config.speed_mps);
    }
    unseen_ = v;
  }
  finish_rt(n);
}

void SpeedEnvelope::assign_rt(const SpeedPlanConfig& config, double first_m,
                              std::span<const double> limits, double unseen_mps) noexcept {
  spacing_ = config.spacing_m;
  set_speed_ = config.speed_mps;
  end_ = config.end_m;
  brake_ = config.brake_fraction * config.accel_mps2;
  first_ = first_m;
  const std::size_t n = std::min(limits.size(), kMaxPoints);
  std::copy_n(limits.begin(), n, limit_.begin());
  unseen_ = unseen_mps;
  finish_rt(n);
}

void SpeedEnvelope::finish_rt(std::size_t n) noexcept {
  // Backward: from every point, braking at brake_ keeps below the limit ahead.
  if (n == 0) {
    count_ = 0;
    return;
  }
  limit_[n - 1] = std::min(limit_[n - 1], unseen_);
  for (std::size_t k = n - 1; k-- > 0;) {
    limit_[k] =
        std::min(limit_[k], std::sqrt(limit_[k + 1] * limit_[k + 1] + 2.0 * brake_ * spacing_));
  }
  count_ = n;
}

double SpeedEnvelope::at_rt(double along) const noexcept {
  double v = unseen_;
  if (count_ > 0) {
    const double u = (along - first_) / spacing_;
    if (u <= 0.0) {
      v = limit_[0];
    } else if (u < static_cast<double>(count_ - 1)) {
      const auto k = static_cast<std::size_t>(u);
      const double w = u - static_cast<double>(k);
      v = (1.0 - w) * limit_[k] + w * limit_[k + 1];
    }
  }
  // Braking to rest at the path's end.
  v = std::min(v, std::sqrt(2.0 * brake_ * std::max(0.0, end_ - along)));
  return std::min(v, set_speed_);
}

SpeedPlan::SpeedPlan(const SpeedPlanConfig& config, std::chrono::nanoseconds period) noexcept
    : config_(config),
      period_s_(static_cast<double>(period.count()) * 1e-9),
      start_steps_(static_cast<std::int64_t>(std::llround(config.start_delay_s / period_s_))) {
  config_.commit_steps = std::clamp<std::size_t>(config_.commit_steps, 1, kCapacity / 2);
  reset_rt();
}

void SpeedPlan::reset_rt() noexcept {
  committed_ = -1;
  moving_from_ = -1;
  ended_at_ = -1;
}

bool SpeedPlan::safe_rt(const PlanState& s, const SpeedEnvelope& envelope) const noexcept {
  // The emergency brake: the acceleration ramped down at the jerk limit to -accel, then held.
  // Once there and below the envelope it stays below (the envelope falls no faster than
  // brake_fraction x accel allows).
  const double a_max = config_.accel_mps2;
  const double jt = config_.jerk_mps3 * period_s_;
  const double t = period_s_;
  PlanState e = s;
  for (int n = 0; n < 100000; ++n) {
    if (e.speed > envelope.at_rt(e.along) + 1e-9) {
      return false;
    }
    if (e.speed <= 0.0 || e.accel <= -a_max) {
      return true;
    }
    const double a = std::max(e.accel - jt, -a_max);
    const double v = e.speed + 0.5 * (e.accel + a) * t;
    e.along += e.speed * t + (2.0 * e.accel + a) * t * t / 6.0;
    e.speed = std::max(v, 0.0);
    e.accel = a;
  }
  return false;
}

PlanState SpeedPlan::next_rt(const PlanState& s, const SpeedEnvelope& envelope) const noexcept {
  const double a_max = config_.accel_mps2;
  const double jerk = config_.jerk_mps3;
  const double t = period_s_;
  auto step = [&](double a) {
    PlanState n;
    n.accel = a;
    n.speed = s.speed + 0.5 * (s.accel + a) * t;
    n.along = s.along + s.speed * t + (2.0 * s.accel + a) * t * t / 6.0;
    if (n.speed <= 0.0 || n.along >= config_.end_m ||
        (n.along >= config_.end_m - kEndReachedM && n.speed < kEndSpeedMps)) {
      // At rest (a stop is always safe); at the path's end, exactly there (braking along
      // sqrt(2 a (end - s)) reaches it only in the limit).
      n.speed = 0.0;
      n.accel = 0.0;
      n.along = n.along >= config_.end_m - kEndReachedM
                    ? config_.end_m
                    : std::max(s.along, std::min(n.along, config_.end_m));
    }
    return n;
  };
  // The largest acceleration within the jerk limit that neither overshoots the set speed (ramped
  // to zero at the jerk limit) nor leaves the emergency brake above the envelope.
  constexpr std::array<double, 5> kShare = {1.0, 0.5, 0.0, -0.5, -1.0};
  for (const double c : kShare) {
    const double a = std::clamp(s.accel + c * jerk * t, -a_max, a_max);
    const PlanState n = step(a);
    if (n.accel > 0.0 && n.speed + n.accel * n.accel / (2.0 * jerk) > config_.speed_mps + 1e-9) {
      continue;
    }
    if (safe_rt(n, envelope)) {
      return n;
    }
  }
  return step(std::max(s.accel - jerk * t, -a_max));
}

void SpeedPlan::advance_rt(std::int64_t step, const SpeedEnvelope& envelope) noexcept {
  const std::int64_t target = step + static_cast<std::int64_t>(config_.commit_steps) - 1;
  while (committed_ < target) {
    const std::int64_t l = committed_ + 1;
    PlanState next;
    next.along = config_.start_m;
    if (l > start_steps_ && committed_ >= 0) {
      next = next_rt(ring_[static_cast<std::size_t>(committed_) % kCapacity], envelope);
    }
    ring_[static_cast<std::size_t>(l) % kCapacity] = next;
    committed_ = l;
    if (moving_from_ < 0 && next.speed > 0.0) {
      moving_from_ = l;
    }
    if (moving_from_ >= 0 && ended_at_ < 0 && next.speed == 0.0 && next.along >= config_.end_m) {
      ended_at_ = l;
    }
  }
}

PlanState SpeedPlan::state_rt(std::int64_t step) const noexcept {
  if (committed_ < 0) {
    PlanState s;
    s.along = config_.start_m;
    return s;
  }
  const std::int64_t oldest =
      std::max<std::int64_t>(0, committed_ - static_cast<std::int64_t>(kCapacity) + 1);
  if (step <= committed_) {
    return ring_[static_cast<std::size_t>(std::max(step, oldest)) % kCapacity];
  }
  // Beyond the committed end: at its speed (what the rows for those steps are planned from; a
  // point measured there is kept where it was seen, whatever the plan then does).
  PlanState s = ring_[static_cast<std::size_t>(committed_) % kCapacity];
  s.along = std::min(s.along + s.speed * static_cast<double>(step - committed_) * period_s_,
                     std::max(s.along, config_.end_m));
  s.accel = 0.0;
  return s;
}

double SpeedPlan::along_rt(std::int64_t step) const noexcept { return state_rt(step).along; }

}  // namespace linetrack::control
