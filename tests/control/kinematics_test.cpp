#include "linetrack/control/kinematics.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "../property_count.hpp"

namespace linetrack::control {
namespace {

DhParameters kr6() {
  DhParameters dh;
  dh.a = {0.260, 0.680, -0.035, 0.0, 0.0, 0.0};
  dh.d = {0.675, 0.0, 0.0, 0.670, 0.0, 0.115};
  dh.alpha = kSphericalWristAlpha;
  dh.theta_offset = {0.0, -0.3, 0.1, 0.0, 0.2, 0.0};
  return dh;
}

JointLimits wide() {
  JointLimits l;
  l.position_min = JointVector::Constant(-10.0);
  l.position_max = JointVector::Constant(10.0);
  return l;
}

TEST(Kinematics, StructureCheckRejectsOtherArms) {
  EXPECT_EQ(ArmKinematics::check_structure(kr6()), "");
  DhParameters bad = kr6();
  bad.alpha[1] = 0.5;
  EXPECT_NE(ArmKinematics::check_structure(bad), "");
  bad = kr6();
  bad.d[1] = 0.1;  // shoulder offset
  EXPECT_NE(ArmKinematics::check_structure(bad), "");
}

TEST(Kinematics, ForwardMatchesHandComputedZeroPose) {
  DhParameters dh = kr6();
  dh.theta_offset.fill(0.0);
  const ArmKinematics kin(dh);
  // All joints zero: upper arm and a3 along base x, forearm (d4) and flange (d6) pointing down.
  const Pose t = kin.forward_rt(JointVector::Zero());
  EXPECT_NEAR(t.translation().x(), 0.260 + 0.680 - 0.035, 1e-12);
  EXPECT_NEAR(t.translation().y(), 0.0, 1e-12);
  EXPECT_NEAR(t.translation().z(), 0.675 - 0.670 - 0.115, 1e-12);
  EXPECT_NEAR(t.linear().col(2).z(), -1.0, 1e-12);
}

// Property: for random joints away from singularities, the IK solution nearest the true joints
// reproduces them, and every solution reproduces the pose.
TEST(Kinematics, RandomPosesRoundTrip) {
  const ArmKinematics kin(kr6());
  std::mt19937_64 rng(20261212);
  std::uniform_real_distribution<double> u(-std::numbers::pi, std::numbers::pi);
  const std::size_t n = tests::property_count(10000);
  std::size_t tested = 0;
  double worst_q = 0.0;
  double worst_pose = 0.0;
  while (tested < n) {
    JointVector q;
    for (int i = 0; i < 6; ++i) {
      q[i] = u(rng);
    }
    // Singular configurations (wrist: theta5 ~ 0; elbow stretched; wrist centre on the axis
    // of joint 1) have no unique joints; they are excluded by a margin, not by luck.
    const double th5 = q[4] + kr6().theta_offset[4];
    const double th3 = q[2] + kr6().theta_offset[2];
    const double gamma = th3 + std::atan2(0.670, -0.035);
    const Pose flange = kin.forward_rt(q);
    const Vec3 wc = flange.translation() - 0.115 * flange.linear().col(2);
    if (std::abs(std::sin(th5)) < 1e-2 || std::abs(std::sin(gamma)) < 1e-2 ||
        std::hypot(wc.x(), wc.y()) < 1e-2) {
      continue;
    }
    ++tested;
    JointVector back;
    ASSERT_EQ(kin.inverse_nearest_rt(flange, q, wide(), back), IkResult::kOk);
    worst_q = std::max(worst_q, (back - q).cwiseAbs().maxCoeff());
    std::array<JointVector, kMaxIkSolutions> all;
    const std::size_t count = kin.inverse_all_rt(flange, all);
    ASSERT_GE(count, 1U);
    for (std::size_t s = 0; s < count; ++s) {
      const Pose p = kin.forward_rt(all[s]);
      worst_pose = std::max(worst_pose, (p.translation() - flange.translation()).norm());
      const Eigen::AngleAxisd err(p.linear().transpose() * flange.linear());
      worst_pose = std::max(worst_pose, std::abs(err.angle()));
    }
  }
  EXPECT_LT(worst_q, 1e-9) << "worst joint error over " << n << " poses";
  EXPECT_LT(worst_pose, 1e-9) << "worst pose error (m or rad) over all solutions";
}

TEST(Kinematics, UnreachablePoseIsReported) {
  const ArmKinematics kin(kr6());
  Pose far = Pose::Identity();
  far.translation() = Vec3(5.0, 0.0, 0.5);
  JointVector q;
  EXPECT_EQ(kin.inverse_nearest_rt(far, JointVector::Zero(), wide(), q), IkResult::kUnreachable);
}

TEST(Kinematics, LimitsExcludeSolutions) {
  const ArmKinematics kin(kr6());
  JointVector q0;
  q0 << 0.3, -1.0, 0.4, 0.2, -1.0, 0.5;
  const Pose flange = kin.forward_rt(q0);
  JointLimits tight = wide();
  tight.position_max[0] = 0.0;  // excludes q0's shoulder branch
  JointVector q;
  const IkResult r = kin.inverse_nearest_rt(flange, q0, tight, q);
  if (r == IkResult::kOk) {
    EXPECT_LE(q[0], 0.0);
  } else {
    EXPECT_EQ(r, IkResult::kOutsideLimits);
  }
}

}  // namespace
}  // namespace linetrack::control
