#include "linetrack/control/kinematics.hpp"

#include <cmath>
#include <numbers>

namespace linetrack::control {
namespace {

Pose dh_transform(double theta, double d, double a, double alpha) noexcept {
  const double ct = std::cos(theta);
  const double st = std::sin(theta);
  const double ca = std::cos(alpha);
  const double sa = std::sin(alpha);
  Pose t = Pose::Identity();
  t.matrix() << ct, -st * ca, st * sa, a * ct,  //
      st, ct * ca, -ct * sa, a * st,            //
      0.0, sa, ca, d,                           //
      0.0, 0.0, 0.0, 1.0;
  return t;
}

double wrap_near(double angle, double reference) noexcept {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  return angle - kTwoPi * std::round((angle - reference) / kTwoPi);
}

}  // namespace

ArmKinematics::ArmKinematics(const DhParameters& dh) : dh_(dh) {}

std::string ArmKinematics::check_structure(const DhParameters& dh) {
  for (std::size_t i = 0; i < kJoints; ++i) {
    if (std::abs(dh.alpha[i] - kSphericalWristAlpha[i]) > 1e-9) {
      return "alpha[" + std::to_string(i) +
             "] must follow the spherical-wrist pattern [-pi/2, 0, -pi/2, pi/2, -pi/2, 0]";
    }
  }
  if (dh.d[1] != 0.0 || dh.d[2] != 0.0 || dh.d[4] != 0.0) {
    return "d[1], d[2] and d[4] must be 0 (no shoulder offset, spherical wrist)";
  }
  if (dh.a[3] != 0.0 || dh.a[4] != 0.0 || dh.a[5] != 0.0) {
    return "a[3], a[4] and a[5] must be 0 (spherical wrist)";
  }
  if (dh.a[1] <= 0.0 || dh.d[3] <= 0.0) {
    return "a[1] (upper arm) and d[3] (forearm) must be positive";
  }
  return {};
}

Pose ArmKinematics::forward_rt(const JointVector& q) const noexcept {
  Pose t = Pose::Identity();
  for (std::size_t i = 0; i < kJoints; ++i) {
    t = t * dh_transform(q[static_cast<Eigen::Index>(i)] + dh_.theta_offset[i], dh_.d[i], dh_.a[i],
                         dh_.alpha[i]);
  }
  return t;
}

std::size_t ArmKinematics::inverse_all_rt(
    const Pose& flange, std::array<JointVector, kMaxIkSolutions>& out) const noexcept {
  const double a1 = dh_.a[0];
  const double a2 = dh_.a[1];
  const double a3 = dh_.a[2];
  const double d1 = dh_.d[0];
  const double d4 = dh_.d[3];
  const double d6 = dh_.d[5];
  const Vec3 wrist = flange.translation() - d6 * flange.linear().col(2);

  // Arm plane: u outward along x1, v along y1 (= -z of the base), origin at joint 2.
  const double link3 = std::hypot(a3, d4);
  const double beta = std::atan2(d4, a3);
  std::size_t n = 0;
  const double theta1_base = std::atan2(wrist.y(), wrist.x());
  for (int shoulder = 0; shoulder < 2; ++shoulder) {
    const double th1 = theta1_base + (shoulder == 0 ? 0.0 : std::numbers::pi);
    const double u = std::cos(th1) * wrist.x() + std::sin(th1) * wrist.y() - a1;
    const double v = -(wrist.z() - d1);
    const double c = (u * u + v * v - a2 * a2 - link3 * link3) / (2.0 * a2 * link3);
    if (c < -1.0 - 1e-12 || c > 1.0 + 1e-12) {
      continue;
    }
    const double gamma0 = std::acos(std::clamp(c, -1.0, 1.0));
    for (int elbow = 0; elbow < 2; ++elbow) {
      const double gamma = elbow == 0 ? gamma0 : -gamma0;  // gamma = theta3 + beta
      const double th3 = gamma - beta;
      const double th2 =
          std::atan2(v, u) - std::atan2(link3 * std::sin(gamma), a2 + link3 * std::cos(gamma));
      // R03 in closed form for alpha = (-pi/2, 0, -pi/2) (check_structure): Rz(th1) Rx(-pi/2)
      // Rz(th2 + th3) Rx(-pi/2), no 4x4 products and no sines of the constant alphas.
      const double c1 = std::cos(th1);
      const double s1 = std::sin(th1);
      const double c23 = std::cos(th2 + th3);
      const double s23 = std::sin(th2 + th3);
      Mat3 r03;
      r03 << c1 * c23, s1, -c1 * s23,  //
          s1 * c23, -c1, -s1 * s23,    //
          -s23, 0.0, -c23;
      const Mat3 r36 = r03.transpose() * flange.linear();
      // With alpha4 = pi/2, alpha5 = -pi/2: z-column = (-c4 s5, -s4 s5, c5),
      // bottom row = (s5 c6, -s5 s6, c5).
      const double s5_abs = std::hypot(r36(0, 2), r36(1, 2));
      // The first wrist solution; the flipped one is (th4 + pi, -th5, th6 + pi).
      const double th5 = std::atan2(s5_abs, r36(2, 2));
      double th4 = 0.0;
      double th6 = 0.0;
      const bool singular = s5_abs <= 1e-12;
      if (!singular) {
        th4 = std::atan2(-r36(1, 2), -r36(0, 2));
        th6 = std::atan2(-r36(2, 1), r36(2, 0));
      } else {
        // Wrist singular: only theta4 + theta6 is defined; put it all on theta6.
        th6 = std::atan2(r36(1, 0), r36(0, 0));
      }
      for (int wrist_flip = 0; wrist_flip < 2; ++wrist_flip) {
        const bool flip = wrist_flip == 1 && !singular;
        const double f4 = flip ? th4 + std::numbers::pi : th4;
        const double f5 = wrist_flip == 1 ? -th5 : th5;
        const double f6 = flip ? th6 + std::numbers::pi : th6;
        JointVector q;
        q << th1, th2, th3, f4, f5, f6;
        for (std::size_t i = 0; i < kJoints; ++i) {
          const auto idx = static_cast<Eigen::Index>(i);
          q[idx] = wrap_near(q[idx] - dh_.theta_offset[i], 0.0);
        }
        out[n++] = q;
      }
    }
  }
  return n;
}

IkResult ArmKinematics::inverse_nearest_rt(const Pose& flange, const JointVector& seed,
                                           const JointLimits& limits,
                                           JointVector& out) const noexcept {
  std::array<JointVector, kMaxIkSolutions> solutions;
  const std::size_t n = inverse_all_rt(flange, solutions);
  if (n == 0) {
    return IkResult::kUnreachable;
  }
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t s = 0; s < n; ++s) {
    JointVector q = solutions[s];
    bool inside = true;
    for (Eigen::Index i = 0; i < static_cast<Eigen::Index>(kJoints); ++i) {
      q[i] = wrap_near(q[i], seed[i]);
      if (q[i] < limits.position_min[i] || q[i] > limits.position_max[i]) {
        inside = false;
      }
    }
    const double dist = (q - seed).squaredNorm();
    if (inside && dist < best) {
      best = dist;
      out = q;
    }
  }
  return std::isfinite(best) ? IkResult::kOk : IkResult::kOutsideLimits;
}

}  // namespace linetrack::control
