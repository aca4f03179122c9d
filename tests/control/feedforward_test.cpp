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
  const FeedforwardModel m = identify_feedforward(u, y, std::chrono::milliseconds(10), 6, 2, 0.0);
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

TEST(Feedforward, RejectsRunsTooShortForTheTaps) {
  std::vector<JointVector> u(20, JointVector::Zero()), y(20, JointVector::Zero());
  EXPECT_THROW(identify_feedforward(u, y, std::chrono::milliseconds(10), 6, 2, 0.0),
               std::invalid_argument);
}

}  // namespace
}  // namespace linetrack::control
