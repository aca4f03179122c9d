#include "linetrack/control/feedforward.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace linetrack::control {
namespace {

// A test plant unrelated to the simulator's: per joint y(k) = a1 y(k-1) + a2 y(k-2) + b u(k-3),
// unit DC gain. Its exact inverse is a 3-future-tap, 2-past-tap filter of the model's form.
struct Plant {
  double a1 = 1.2;
  double a2 = -0.36;
  std::vector<double> u_hist = std::vector<double>(4, 0.0);
  double y1 = 0.0;
  double y2 = 0.0;
  double step(double u) {
    u_hist.insert(u_hist.begin(), u);
    u_hist.pop_back();
    const double b = 1.0 - a1 - a2;
    const double y = a1 * y1 + a2 * y2 + b * u_hist[3];
    y2 = y1;
    y1 = y;
    return y;
  }
};

TEST(Feedforward, IdentifiesTheExactInverseOfAKnownPlant) {
  const std::size_t n = 3000;
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<JointVector> u(n), y(n);
  std::vector<Plant> plants(kJoints);
  double filtered = 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    filtered = 0.9 * filtered + 0.1 * noise(rng);
    for (std::size_t j = 0; j < kJoints; ++j) {
      u[k][static_cast<Eigen::Index>(j)] = filtered * (1.0 + 0.1 * static_cast<double>(j));
    }
  }
  // y(k) is measured before u(k) is sent: it is the plant output after u(k-1).
  for (std::size_t k = 0; k < n; ++k) {
    for (std::size_t j = 0; j < kJoints; ++j) {
      y[k][static_cast<Eigen::Index>(j)] = plants[j].y1;
    }
    for (std::size_t j = 0; j < kJoints; ++j) {
      plants[j].step(u[k][static_cast<Eigen::Index>(j)]);
    }
  }
  const FeedforwardModel m =
      identify_feedforward(u, y, std::chrono::milliseconds(10), 6, 2, 0, 0.0);
  for (std::size_t j = 0; j < kJoints; ++j) {
    EXPECT_LT(m.fit_rms_rad[j], 1e-9);
  }
  // Track a new trajectory: with the model, the plant follows it exactly (after start-up).
  std::vector<Plant> p2(kJoints);
  DesiredWindow w;
  double worst = 0.0;
  auto qd = [](long k) {
    return JointVector::Constant(std::sin(0.05 * static_cast<double>(std::max(0L, k))));
  };
  for (long k = 0; k < 400; ++k) {
    for (std::ptrdiff_t i = -8; i <= 64; ++i) {
      w.at(i) = qd(k + i);
    }
    const JointVector cmd = apply_feedforward_rt(m, w);
    if (k > 80) {  // after the start-up transient (plant poles at 0.6) has died out
      worst = std::max(worst, std::abs(p2[0].y1 - qd(k)[0]));
    }
    for (std::size_t j = 0; j < kJoints; ++j) {
      p2[j].step(cmd[static_cast<Eigen::Index>(j)]);
    }
  }
  EXPECT_LT(worst, 1e-6);
}

// Six of the plants above, each disturbed by its neighbour's acceleration (joint j by joint
// j - 1, joint 1 by none): y_j(k) += g (y_l(k-1) - 2 y_l(k-2) + y_l(k-3)), the coupling an arm's
// inertia matrix makes. Its exact inverse is the coupled model with 3 cross taps; a model per
// joint cannot hold it.
struct CoupledPlant {
  static constexpr double kCoupling = 0.2;
  std::vector<Plant> joints = std::vector<Plant>(kJoints);
  std::vector<JointVector> history = std::vector<JointVector>(3, JointVector::Zero());
  [[nodiscard]] JointVector output() const {
    JointVector y;
    for (std::size_t j = 0; j < kJoints; ++j) {
      y[static_cast<Eigen::Index>(j)] = joints[j].y1;
    }
    return y;
  }
  void step(const JointVector& u) {
    const JointVector acc = history[0] - 2.0 * history[1] + history[2];
    for (std::size_t j = 0; j < kJoints; ++j) {
      joints[j].step(u[static_cast<Eigen::Index>(j)]);
      if (j > 0) {
        joints[j].y1 += kCoupling * acc[static_cast<Eigen::Index>(j - 1)];
      }
    }
    history.insert(history.begin(), output());
    history.pop_back();
  }
};

TEST(Feedforward, ACoupledModelHoldsTheCouplingAModelPerJointCannot) {
  const std::size_t n = 4000;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<JointVector> u(n), y(n);
  JointVector filtered = JointVector::Zero();
  for (std::size_t k = 0; k < n; ++k) {
    for (Eigen::Index j = 0; j < 6; ++j) {  // independent per joint: the coupling is identifiable
      filtered[j] = 0.9 * filtered[j] + 0.1 * noise(rng);
    }
    u[k] = filtered;
  }
  CoupledPlant plant;
  for (std::size_t k = 0; k < n; ++k) {
    y[k] = plant.output();
    plant.step(u[k]);
  }
  const auto period = std::chrono::milliseconds(10);
  const FeedforwardModel per_joint = identify_feedforward(u, y, period, 6, 2, 0, 0.0);
  const FeedforwardModel coupled = identify_feedforward(u, y, period, 6, 2, 3, 0.0);
  EXPECT_EQ(coupled.cross_taps, 3U);
  for (std::size_t j = 1; j < kJoints; ++j) {
    EXPECT_LT(coupled.fit_rms_rad[j], 1e-9) << "joint " << j + 1;
    EXPECT_GT(per_joint.fit_rms_rad[j], 1e-3) << "joint " << j + 1;
  }
  // joint_weights and set_joint_weights are each other's inverse, in the regressor's order.
  FeedforwardModel copy = coupled;
  copy.cross = {};
  for (std::size_t j = 0; j < kJoints; ++j) {
    set_joint_weights(copy, j, joint_weights(coupled, j));
  }
  EXPECT_EQ(copy.cross, coupled.cross);
  EXPECT_EQ(joint_weights(coupled, 0).size(),
            static_cast<Eigen::Index>(feedforward_joint_weights(6, 2, 3)));
  // Tracking a trajectory whose joints move differently: the coupled model follows it exactly,
  // the model per joint leaves the neighbours' accelerations in every joint but the first.
  auto track = [](const FeedforwardModel& m) {
    CoupledPlant p;
    DesiredWindow w;
    auto qd = [](long k) {
      JointVector q;
      for (Eigen::Index j = 0; j < 6; ++j) {
        q[j] =
            std::sin((0.03 + 0.01 * static_cast<double>(j)) * static_cast<double>(std::max(0L, k)));
      }
      return q;
    };
    double worst = 0.0;
    for (long k = 0; k < 600; ++k) {
      for (std::ptrdiff_t i = -8; i <= 64; ++i) {
        w.at(i) = qd(k + i);
      }
      const JointVector cmd = apply_feedforward_rt(m, w);
      if (k > 100) {
        worst = std::max(worst, (p.output() - qd(k)).cwiseAbs().maxCoeff());
      }
      p.step(cmd);
    }
    return worst;
  };
  EXPECT_LT(track(coupled), 1e-6);
  EXPECT_GT(track(per_joint), 1e-3);
}

TEST(Feedforward, RejectsRunsTooShortForTheTaps) {
  std::vector<JointVector> u(20, JointVector::Zero()), y(20, JointVector::Zero());
  EXPECT_THROW(identify_feedforward(u, y, std::chrono::milliseconds(10), 6, 2, 0, 0.0),
               std::invalid_argument);
  // Cross taps beyond the future taps or the model's arrays.
  std::vector<JointVector> long_u(4000, JointVector::Zero()), long_y(4000, JointVector::Zero());
  EXPECT_THROW(identify_feedforward(long_u, long_y, std::chrono::milliseconds(10), 6, 2, 7, 0.0),
               std::invalid_argument);
  EXPECT_THROW(identify_feedforward(long_u, long_y, std::chrono::milliseconds(10), 32, 2, 17, 0.0),
               std::invalid_argument);
}

}  // namespace
}  // namespace linetrack::control
