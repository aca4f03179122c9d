#include "linetrack/control/camera_module.hpp"

#include <gtest/gtest.h>

#include "linetrack/control/pose_history.hpp"

namespace linetrack::control {
namespace {

Pose looking_down(const Vec3& at) {
  Pose p = Pose::Identity();
  p.linear().col(0) = Vec3(0, 1, 0);
  p.linear().col(1) = Vec3(1, 0, 0);
  p.linear().col(2) = Vec3(0, 0, -1);
  p.translation() = at;
  return p;
}

class CameraModuleTest : public ::testing::Test {
 protected:
  DhParameters dh_{};
  ArmKinematics kin_{dh_};
  CameraModule module_{kin_, CameraMount{}, Pose::Identity()};
};

TEST_F(CameraModuleTest, ProjectAndBackProjectRoundTrip) {
  const Pose cam = looking_down(Vec3(0.1, 0.2, 0.4));
  CalibrationParams p;
  p.optical_axis_rotation_rad = 0.02;
  p.scale_error = 0.0;
  for (const Vec3& world : {Vec3(0.15, 0.18, 0.0), Vec3(0.05, 0.3, 0.0), Vec3(0.1, 0.2, 0.0)}) {
    double xi = 0;
    double eta = 0;
    ASSERT_TRUE(module_.project_rt(cam, world, p, xi, eta));
    Vec3 back;
    ASSERT_TRUE(module_.line_point_rt(cam, xi, eta, p, back));
    EXPECT_NEAR((back - world).norm(), 0.0, 1e-12);
  }
}

TEST_F(CameraModuleTest, ScaleErrorScalesTheDepth) {
  const Pose cam = looking_down(Vec3(0.0, 0.0, 0.4));
  CalibrationParams p;
  p.scale_error = 0.01;
  Vec3 point;
  // xi is along camera x = world y.
  ASSERT_TRUE(module_.line_point_rt(cam, 0.05, 0.0, p, point));
  EXPECT_NEAR(point.y(), 0.05 * 0.4 * 1.01, 1e-12);
}

TEST_F(CameraModuleTest, PoseAtCorrectedExposureInterpolatesTheHistory) {
  PoseHistory h;
  for (int k = 0; k < 10; ++k) {
    h.push_rt(std::chrono::milliseconds(20 * k), JointVector::Constant(0.01 * k));
  }
  JointVector q;
  ASSERT_TRUE(h.interpolate_rt(std::chrono::milliseconds(50), q));
  EXPECT_NEAR(q[0], 0.025, 1e-15);
  EXPECT_FALSE(h.interpolate_rt(std::chrono::milliseconds(181), q));
  CalibrationParams p;
  p.time_offset_s = -0.035;  // more than one step back
  Pose cam;
  ASSERT_TRUE(module_.camera_pose_at_rt(h, std::chrono::milliseconds(100), p, cam));
  EXPECT_TRUE(cam.isApprox(kin_.forward_rt(JointVector::Constant(0.0325))));
}

}  // namespace
}  // namespace linetrack::control
