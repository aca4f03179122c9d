// The MuJoCo model of the cell's arm (config/arm/kr6_class.xml) against the cell's own
// kinematics: the same flange pose for the same joints, so the rigid-body arm is the robot the
// controller's nominal model describes.
#include "linetrack/drivers/sim/mujoco_arm.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <memory>
#include <random>
#include <string>

#include "alloc_probe.hpp"
#include "linetrack/control/kinematics.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::drivers::sim {
namespace {

struct ModelDeleter {
  void operator()(mjModel* m) const noexcept { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const noexcept { mj_deleteData(d); }
};

std::unique_ptr<mjModel, ModelDeleter> load_model() {
  const std::string path = std::string(LINETRACK_SOURCE_DIR) + "/config/arm/kr6_class.xml";
  std::array<char, 1000> error{};
  mjModel* m = mj_loadXML(path.c_str(), nullptr, error.data(), static_cast<int>(error.size()));
  EXPECT_NE(m, nullptr) << path << ": " << error.data();
  return std::unique_ptr<mjModel, ModelDeleter>(m);
}

TEST(MujocoArm, KinematicsAreTheCellsDhTable) {
  const firmware::AppConfig c =
      firmware::load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  const control::ArmKinematics kin(c.cycle.dh);
  const auto model = load_model();
  ASSERT_NE(model, nullptr);
  ASSERT_EQ(model->nq, 6);
  const std::unique_ptr<mjData, DataDeleter> data(mj_makeData(model.get()));
  const int flange = mj_name2id(model.get(), mjOBJ_SITE, "flange");
  ASSERT_GE(flange, 0);
  std::mt19937_64 rng(7);
  double worst_m = 0.0;
  double worst_rot = 0.0;
  for (int n = 0; n < 200; ++n) {
    control::JointVector q;
    for (int j = 0; j < 6; ++j) {
      std::uniform_real_distribution<double> u(model->jnt_range[2 * j],
                                               model->jnt_range[2 * j + 1]);
      q[j] = u(rng);
      data->qpos[j] = q[j];
    }
    mj_kinematics(model.get(), data.get());
    const control::Pose p = kin.forward_rt(q);
    for (int r = 0; r < 3; ++r) {
      worst_m = std::max(worst_m, std::abs(data->site_xpos[3 * flange + r] - p.translation()[r]));
      for (int k = 0; k < 3; ++k) {
        worst_rot = std::max(worst_rot,
                             std::abs(data->site_xmat[9 * flange + 3 * r + k] - p.linear()(r, k)));
      }
    }
  }
  EXPECT_LT(worst_m, 1e-9);
  EXPECT_LT(worst_rot, 1e-9);
}

}  // namespace
}  // namespace linetrack::drivers::sim

namespace linetrack::drivers::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Servo gains for the model: the velocity loops at 25 Hz on the inertia each joint sees at the
// home pose (mass matrix diagonal), the integral corner at 8 Hz, the position loops at 4 Hz:
// the few-Hz closed loop of an industrial arm.
MujocoArmConfig servo_for(const control::JointVector& home) {
  MujocoArmConfig c;
  c.model_file = std::string(LINETRACK_SOURCE_DIR) + "/config/arm/kr6_class.xml";
  const auto model = load_model();
  const std::unique_ptr<mjData, DataDeleter> data(mj_makeData(model.get()));
  for (int j = 0; j < 6; ++j) {
    data->qpos[j] = home[j];
  }
  mj_forward(model.get(), data.get());
  std::array<mjtNum, 36> full{};
  mj_fullM(model.get(), full.data(), data->qM);
  const std::array<double, 6> limits{1500, 1500, 800, 150, 150, 80};
  for (std::size_t j = 0; j < 6; ++j) {
    JointServoConfig& s = c.joints[j];
    s.velocity_gain_nms = full[7 * j] * 2.0 * kPi * 25.0;
    s.velocity_integral_time_s = 1.0 / (2.0 * kPi * 8.0);
    s.position_gain_per_s = 2.0 * kPi * 4.0;
    s.velocity_feedforward = 1.0;
    s.torque_limit_nm = limits[j];
  }
  return c;
}

control::JointVector home() {
  control::JointVector q;
  q << -0.5, -1.0, 0.2, 0.0, -1.0, 0.0;
  return q;
}

// Held at rest, gravity does not move the arm: the servo's integrators start where gravity pulls.
TEST(MujocoArm, HoldsItsPoseAgainstGravity) {
  MujocoArm arm(servo_for(home()), 0.02, 20);
  arm.reset(home());
  for (int k = 0; k < 100; ++k) {  // 2 s
    arm.command(home());
    arm.begin_cycle();
    for (int s = 0; s < 20; ++s) {
      arm.substep();
    }
  }
  EXPECT_LT((arm.position() - home()).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_GT(std::abs(arm.torque()[1]), 50.0);  // joint 2 carries the arm
  EXPECT_EQ(arm.stats().saturated_ticks, 0U);
}

// The shipped configs' gear stiffness and damping (docs/arm.md).
void make_elastic(MujocoArmConfig& c) {
  c.joint_stiffness = {3e5, 3e5, 1.5e5, 2.5e4, 2.5e4, 1e4};
  c.joint_spring_damping = {80, 80, 40, 4, 3, 1.5};
}

// Elastic gears: held at rest the links sag by their gravity pull over the stiffness (the
// motors, and so the encoders, stay at the setpoint), and stay there.
TEST(MujocoArm, ElasticGearsSagUnderGravityAndTheMotorsHoldTheSetpoint) {
  MujocoArmConfig c = servo_for(home());
  make_elastic(c);
  MujocoArm arm(c, 0.02, 20);
  arm.reset(home());
  const control::JointVector sag0 = arm.link_position() - arm.position();
  for (int k = 0; k < 100; ++k) {  // 2 s
    arm.command(home());
    arm.begin_cycle();
    for (int s = 0; s < 20; ++s) {
      arm.substep();
    }
  }
  const control::JointVector sag = arm.link_position() - arm.position();
  const auto hz = arm.elastic_frequencies_hz();
  std::printf("gear spring frequencies at the zero pose (Hz): %.1f %.1f %.1f %.1f %.1f %.1f\n",
              hz[0], hz[1], hz[2], hz[3], hz[4], hz[5]);
  for (double f : hz) {
    EXPECT_GT(f, 5.0);  // an industrial arm's first modes: several Hz and up
  }
  std::printf("static deflection (mrad): %.3f %.3f %.3f %.3f %.3f %.3f\n", 1e3 * sag[0],
              1e3 * sag[1], 1e3 * sag[2], 1e3 * sag[3], 1e3 * sag[4], 1e3 * sag[5]);
  EXPECT_LT((arm.position() - home()).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_GT(std::abs(sag[1]), 5e-4);  // joint 2 carries the arm: about a milliradian
  EXPECT_LT(std::abs(sag[1]), 5e-3);
  EXPECT_LT((sag - sag0).cwiseAbs().maxCoeff(), 2e-5);  // started in equilibrium
  // The rigid model: no deflection at all.
  MujocoArm rigid(servo_for(home()), 0.02, 20);
  rigid.reset(home());
  EXPECT_EQ(rigid.link_position(), rigid.position());
}

// Moved, an elastic gear lets the link swing against the motor: on a quick step of joint 1 the
// deflection rises far above its static value (none: joint 1's axis is vertical) and rings
// down; the link settles at the setpoint plus its sag.
TEST(MujocoArm, AnElasticGearSwingsOnAStepAndSettles) {
  MujocoArmConfig c = servo_for(home());
  make_elastic(c);
  const double period = 0.004;
  MujocoArm arm(c, period, 8);
  arm.reset(home());
  const double sag0 = arm.link_position()[0] - arm.position()[0];
  control::JointVector target = home();
  target[0] += 0.02;
  double swing = 0.0;
  for (int k = 0; k < 500; ++k) {  // 2 s
    arm.command(k >= 1 ? target : home());
    arm.begin_cycle();
    for (int s = 0; s < 8; ++s) {
      arm.substep();
      swing = std::max(swing, std::abs(arm.link_position()[0] - arm.position()[0] - sag0));
    }
  }
  std::printf("joint 1 step of 20 mrad: largest dynamic deflection %.4f mrad\n", 1e3 * swing);
  // The servo's torque (at most its 1500 N m limit: the step saturates it) winds the spring up
  // by up to that over the stiffness.
  EXPECT_GT(swing, 1e-4);
  EXPECT_LT(swing, 1.2 * 1500.0 / 3e5);
  EXPECT_NEAR(arm.position()[0], target[0], 2e-4);
  EXPECT_NEAR(arm.link_position()[0] - arm.position()[0], sag0, 2e-5);
}

// A spring the physics step cannot integrate (MuJoCo's Euler step takes it explicitly: it would
// blow up to NaN) is refused with the stiffness it could take.
TEST(MujocoArm, AGearSpringTooStiffForThePhysicsStepIsRefused) {
  MujocoArmConfig c = servo_for(home());
  make_elastic(c);
  c.joint_stiffness[5] = 1e8;
  try {
    MujocoArm arm(c, 0.02, 20);
    ADD_FAILURE() << "loaded";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("joint 6's gear spring of 1e+08 N m/rad rings at"));
    EXPECT_THAT(e.what(), ::testing::HasSubstr("too stiff for the physics step of 0.0005 s"));
  }
}

TEST(MujocoArm, ElasticGearsAreRefusedOnAModelWithoutTheJoint) {
  MujocoArmConfig c = servo_for(home());
  make_elastic(c);
  const std::string bad = ::testing::TempDir() + "/no_j3.xml";
  {
    std::ofstream f(bad);
    f << "<mujoco><worldbody><body><joint name='j1'/><geom size='0.1' mass='1'/></body>"
         "</worldbody></mujoco>";
  }
  c.model_file = bad;
  try {
    MujocoArm arm(c, 0.02, 20);
    ADD_FAILURE() << "loaded";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("no_j3.xml': no joint 'j2' to make elastic"));
  }
}

// A small setpoint step on each joint, feedback alone (no velocity feedforward): it arrives
// after the dead time and settles with the few-Hz bandwidth of the position loop (63 % between
// 20 and 150 ms after its ramp, no overshoot beyond 30 %).
TEST(MujocoArm, AStepIsFollowedBehindTheDeadTimeWithAFewHertzOfBandwidth) {
  const double period = 0.004;
  // The step was commanded in cycle 1; its ramp begins dead_time (2) cycles later and lasts one.
  const double ramp_end = (1 + 2 + 1) * period;
  for (std::size_t j = 0; j < 6; ++j) {
    MujocoArmConfig c = servo_for(home());
    for (JointServoConfig& s : c.joints) {
      s.velocity_feedforward = 0.0;
    }
    MujocoArm arm(c, period, 8);
    arm.reset(home());
    control::JointVector target = home();
    target[static_cast<Eigen::Index>(j)] += 0.01;
    double peak = 0.0;
    double t63 = -1.0;
    for (int k = 0; k < 250; ++k) {  // 1 s
      arm.command(k >= 1 ? target : home());
      arm.begin_cycle();
      for (int s = 0; s < 8; ++s) {
        arm.substep();
      }
      const double moved =
          arm.position()[static_cast<Eigen::Index>(j)] - home()[static_cast<Eigen::Index>(j)];
      peak = std::max(peak, moved);
      if (t63 < 0.0 && moved >= 0.0063) {
        t63 = (k + 1) * period;
      }
    }
    EXPECT_GT(t63 - ramp_end, 0.02) << "joint " << j + 1;
    EXPECT_LT(t63 - ramp_end, 0.15) << "joint " << j + 1;
    EXPECT_LT(peak, 0.013) << "joint " << j + 1;
    const double settled =
        arm.position()[static_cast<Eigen::Index>(j)] - home()[static_cast<Eigen::Index>(j)];
    EXPECT_NEAR(settled, 0.01, 2e-4) << "joint " << j + 1;
  }
}

// On a ramp the arm can follow (0.1 rad/s), the vendor's velocity feedforward takes most of the
// lag away: behind the dead time, the lag at the ramp's end is under a third of the feedback's.
TEST(MujocoArm, TheVelocityFeedforwardTakesTheLagOffARamp) {
  const double period = 0.004;
  for (std::size_t j = 0; j < 6; ++j) {
    std::array<double, 2> lag{};
    for (int ff = 0; ff < 2; ++ff) {
      MujocoArmConfig c = servo_for(home());
      for (JointServoConfig& s : c.joints) {
        s.velocity_feedforward = ff;
      }
      MujocoArm arm(c, period, 8);
      arm.reset(home());
      const auto i = static_cast<Eigen::Index>(j);
      for (int k = 0; k < 50 + 3; ++k) {  // ramp over cycles 0..49, the dead time 2, then its end
        control::JointVector sp = home();
        sp[i] += 0.1 * period * std::min(k, 50);
        arm.command(sp);
        arm.begin_cycle();
        for (int s = 0; s < 8; ++s) {
          arm.substep();
        }
      }
      lag[static_cast<std::size_t>(ff)] = home()[i] + 0.1 * period * 50 - arm.position()[i];
    }
    EXPECT_GT(lag[0], 0.0) << "joint " << j + 1;
    EXPECT_LT(std::abs(lag[1]), lag[0] / 3.0)
        << "joint " << j + 1 << ": " << lag[1] << " vs " << lag[0];
  }
}

// A setpoint jump no real arm can follow saturates the torque (counted, never beyond the
// limit), and the arm still gets there and rests there.
TEST(MujocoArm, ATorqueLimitSaturatesAndTheArmStillSettles) {
  MujocoArm arm(servo_for(home()), 0.004, 8);
  arm.reset(home());
  control::JointVector target = home();
  target[0] += 0.5;
  double peak = 0.0;
  for (int k = 0; k < 750; ++k) {  // 3 s
    arm.command(target);
    arm.begin_cycle();
    for (int s = 0; s < 8; ++s) {
      arm.substep();
    }
    peak = std::max(peak, arm.position()[0] - home()[0]);
    EXPECT_LE(std::abs(arm.torque()[0]), 1500.0 + 1e-9);
  }
  EXPECT_GT(arm.stats().saturated_ticks, 10U);
  EXPECT_NEAR(arm.position()[0] - home()[0], 0.5, 2e-3);
  EXPECT_LT(std::abs(arm.velocity()[0]), 1e-3);
  EXPECT_LT(std::abs(arm.torque()[0]), 1500.0 * 0.5);  // resting: no longer saturated
  EXPECT_LT(peak, 0.5 * 1.5);
}

TEST(MujocoArm, AModelThatIsNotTheArmIsRefusedByItsFile) {
  MujocoArmConfig c = servo_for(home());
  c.model_file = "/nonexistent/arm.xml";
  EXPECT_THROW(MujocoArm(c, 0.02, 20), std::runtime_error);
  c = servo_for(home());
  c.servo_rate_hz = 1000.0;  // the model's step is 0.5 ms
  try {
    MujocoArm arm(c, 0.02, 20);
    FAIL() << "accepted a servo rate other than the model's step";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("kr6_class.xml"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace linetrack::drivers::sim

namespace linetrack::drivers::sim {
namespace {

// The arm steps where the cell runs, in the loop thread on the wall clock: no allocator call in
// its cycles (MuJoCo works in mjData's own arena, allocated at set-up).
TEST(MujocoArm, ItsCyclesAllocateNothing) {
  MujocoArm arm(servo_for(home()), 0.004, 8);
  arm.reset(home());
  control::JointVector sp = home();
  linetrack_alloc_probe_reset();
  linetrack_alloc_probe_count_this_thread(true);
  for (int k = 0; k < 500; ++k) {
    sp[0] += 1e-4;
    arm.command(sp);
    arm.begin_cycle();
    for (int s = 0; s < 8; ++s) {
      arm.substep();
    }
  }
  linetrack_alloc_probe_count_this_thread(false);
  const LinetrackAllocCounts c = linetrack_alloc_probe_counts();
  EXPECT_EQ(allocations(c), 0U);
  EXPECT_EQ(c.free_calls, 0U);
}

}  // namespace
}  // namespace linetrack::drivers::sim
