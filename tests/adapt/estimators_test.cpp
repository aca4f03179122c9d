#include <gtest/gtest.h>

#include <random>

#include "linetrack/adapt/adaptation.hpp"
#include "linetrack/adapt/rotation_estimator.hpp"
#include "linetrack/firmware/sim_session.hpp"

namespace linetrack::adapt {
namespace {

firmware::AppConfig paper(const std::vector<std::string>& sets) {
  return firmware::load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml",
                                   sets);
}

// The test motion (paper sec. 2.1) on the simulated cell recovers dk and dm, for several truths.
TEST(TimeScaleEstimator, RecoversTimeOffsetAndScaleFromTheTestMotion) {
  struct Truth {
    double dt, rot, dm;
  };
  for (const Truth& t : {Truth{0.010, 0.015, 0.003}, Truth{-0.007, -0.02, -0.004},
                         Truth{0.0, 0.0, 0.0}, Truth{0.015, 0.005, 0.006}}) {
    const auto c = paper({"sim.truth.time_offset_s=" + std::to_string(t.dt),
                          "sim.truth.optical_axis_rotation_rad=" + std::to_string(t.rot),
                          "sim.truth.scale_error=" + std::to_string(t.dm)});
    firmware::SimSession s(c, control::CalibrationParams{}, false);
    const firmware::CalibrationResult r = s.calibrate();
    SCOPED_TRACE("truth " + std::to_string(t.dt) + " s, " + std::to_string(t.dm));
    EXPECT_TRUE(r.estimate.accepted) << r.estimate.reason;
    EXPECT_NEAR(r.estimate.time_offset_s, t.dt, 0.5e-3);
    EXPECT_NEAR(r.estimate.scale_error, t.dm, 5e-4);
    EXPECT_NEAR(r.estimate.dk_steps * 0.020, r.estimate.time_offset_s, 1e-12);
    EXPECT_GT(r.estimate.frames, 100U);
    EXPECT_LT(r.estimate.se_time_offset_s, 2e-4);
  }
}

TEST(TimeScaleEstimator, TooLittleExcitationIsNotAccepted) {
  const auto c = paper({"sim.truth.time_offset_s=0.01", "adapt.test_motion.amplitude_m=0.0002",
                        "adapt.test_motion.max_speed_mps=0.002"});
  firmware::SimSession s(c, control::CalibrationParams{}, false);
  const firmware::CalibrationResult r = s.calibrate();
  EXPECT_FALSE(r.estimate.accepted);
  EXPECT_NE(r.estimate.reason.find("standard error"), std::string::npos) << r.estimate.reason;
}

TEST(TimeScaleEstimator, RefusesWhenTheLineIsNotVisible) {
  // The cable runs 0.2 m beside the path: outside the 0.3 m wide field of view.
  const auto c = paper({"sim.line.points=[[-1, 0.2], [3, 0.2]]"});
  firmware::SimSession s(c, control::CalibrationParams{}, false);
  EXPECT_THROW((void)s.calibrate(), firmware::TaskError);
}

// Synthetic frames of a straight line seen by a camera moving along it, with a known rotation:
// eq. 15 recovers it, and a fifth of the rows replaced by garbage does not move the median.
TEST(RotationEstimator, RecoversTheRotationAndIgnoresBadRows) {
  control::DhParameters dh;  // unused by the geometry below
  const control::ArmKinematics kin(dh);
  const control::CameraModule module(kin, control::CameraMount{}, control::Pose::Identity());
  RotationConfig cfg;
  cfg.min_equations = 20;
  RotationEstimator est(module, cfg);
  control::CalibrationParams truth;
  truth.optical_axis_rotation_rad = 0.012;
  const control::CalibrationParams nominal;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> junk(-0.3, 0.3);
  std::uniform_int_distribution<int> pick(0, 4);
  const double step = 0.014;
  for (int k = 0; k < 80; ++k) {
    FrameRecord f;
    f.step = k;
    f.camera.linear().col(0) = control::Vec3(0, 1, 0);
    f.camera.linear().col(1) = control::Vec3(1, 0, 0);
    f.camera.linear().col(2) = control::Vec3(0, 0, -1);
    f.camera.translation() = control::Vec3(step * k, 0.002 * std::sin(0.3 * k), 0.4);
    f.camera_later = f.camera;
    f.camera_later.translation() =
        control::Vec3(step * (k + 0.05), 0.002 * std::sin(0.3 * (k + 0.05)), 0.4);
    f.rows.count = 8;
    for (std::size_t i = 0; i < f.rows.count; ++i) {
      // The line y = 0.01 + 0.05 x; measured where the rows of steps k + i cross it.
      const double x = step * (k + static_cast<double>(i));
      const control::Vec3 p(x, 0.01 + 0.05 * x, 0.0);
      double xi = 0.0;
      double eta = 0.0;
      ASSERT_TRUE(module.project_rt(f.camera, p, truth, xi, eta));
      f.rows.xi[i] = pick(rng) == 0 && i > 0 ? junk(rng) : xi;
      f.rows.eta[i] = eta;
      f.rows.valid[i] = true;
    }
    est.add_frame(f, nominal);
  }
  const RotationEstimate e = est.estimate();
  EXPECT_TRUE(e.accepted);
  EXPECT_GT(e.equations, 100U);
  EXPECT_NEAR(e.rotation_rad, 0.012, 2e-4);
}

// A bending line followed by a camera that moves with it, the poses taken 10 ms too early (an
// uncompensated time offset): the bends make the offset look like a rotation that changes sign
// with the curvature. The joint fit of eq. 13 separates the two.
TEST(RotationEstimator, SeparatesAnUncompensatedTimeOffsetOnBends) {
  control::DhParameters dh;
  const control::ArmKinematics kin(dh);
  const control::CameraModule module(kin, control::CameraMount{}, control::Pose::Identity());
  const double period = 0.02;
  const double speed = 0.7;
  const double dk = 0.010;
  const double alpha = -0.008;
  auto line = [](double x) { return 0.03 * std::sin(9.0 * x) + 0.01 * std::sin(23.0 * x); };
  auto camera_at = [&](double t) {
    control::Pose c = control::Pose::Identity();
    c.linear().col(0) = control::Vec3(0, 1, 0);
    c.linear().col(1) = control::Vec3(1, 0, 0);
    c.linear().col(2) = control::Vec3(0, 0, -1);
    const double x = speed * t;
    c.translation() = control::Vec3(x, line(x - 0.01), 0.4);  // follows the line, a bit late
    return c;
  };
  control::CalibrationParams truth;
  truth.optical_axis_rotation_rad = alpha;
  auto run = [&](double prior_s) {
    RotationConfig cfg;
    cfg.min_equations = 20;
    cfg.window = 4000;
    cfg.time_offset_prior_s = prior_s;
    RotationEstimator est(module, cfg);
    const control::CalibrationParams nominal;
    std::mt19937_64 rng(11);
    std::normal_distribution<double> noise(0.0, 2e-5);  // ~0.02 px at f = 1000 px
    for (int k = 0; k < 120; ++k) {
      const double t = period * k;
      FrameRecord f;
      f.step = k;
      f.camera = camera_at(t);
      f.camera_later = camera_at(t + kTimeOffsetProbeS);
      const control::Pose real = camera_at(t + dk);
      f.rows.count = 8;
      for (std::size_t i = 0; i < f.rows.count; ++i) {
        const double x = speed * (t + period * static_cast<double>(i));
        double xi = 0.0;
        double eta = 0.0;
        EXPECT_TRUE(module.project_rt(real, control::Vec3(x, line(x), 0.0), truth, xi, eta));
        f.rows.xi[i] = xi + noise(rng);
        f.rows.eta[i] = eta;
        f.rows.valid[i] = true;
      }
      est.add_frame(f, nominal);
    }
    return est.estimate();
  };
  const RotationEstimate joint = run(0.05);
  const RotationEstimate plain = run(1e-6);  // dk pinned at the nominal: plain eq. 15
  EXPECT_TRUE(joint.accepted);
  EXPECT_NEAR(joint.rotation_rad, alpha, 5e-4);
  EXPECT_NEAR(joint.time_offset_s, dk, 1.5e-3);
  // The same data without the nuisance: the rotation absorbs the offset (the test has teeth).
  EXPECT_GT(std::abs(plain.rotation_rad - alpha), 4.0 * std::abs(joint.rotation_rad - alpha));
  RecordProperty("joint_rotation_rad", std::to_string(joint.rotation_rad));
  RecordProperty("plain_rotation_rad", std::to_string(plain.rotation_rad));
  RecordProperty("joint_time_offset_s", std::to_string(joint.time_offset_s));
}

TEST(Guard, BoundsAndRatesHold) {
  GuardConfig g;
  g.max_abs_rotation_rad = 0.05;
  g.max_rate_rotation_rad_s = 0.01;
  control::CalibrationParams cur;
  control::CalibrationParams want;
  want.optical_axis_rotation_rad = 0.2;
  want.time_offset_s = 0.5;
  const auto out = guard_parameters(cur, want, 1.0, g);
  EXPECT_DOUBLE_EQ(out.optical_axis_rotation_rad, 0.01);  // rate
  EXPECT_DOUBLE_EQ(out.time_offset_s, g.max_rate_time_offset * 1.0);
  control::CalibrationParams near = cur;
  near.optical_axis_rotation_rad = 0.049;
  EXPECT_DOUBLE_EQ(guard_parameters(near, want, 10.0, g).optical_axis_rotation_rad, 0.05);  // bound
}

}  // namespace
}  // namespace linetrack::adapt
