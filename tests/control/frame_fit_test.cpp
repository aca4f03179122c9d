// FrameFit (control/src/frame_fit.hpp, private to control/): a frame's line points smoothed over
// the whole frame (control.smoothing_degree) or locally (control.smoothing_halfwidth_m).
#include "frame_fit.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <random>

namespace linetrack::control {
namespace {

constexpr double kKinkAt = 0.6;

/// A straight line at -12.5 degrees to the path until kKinkAt, at +12.5 degrees after: one
/// 25-degree slope discontinuity (the speed sweep's kink line).
double kink(double x) {
  const double t = std::tan(12.5 * M_PI / 180.0);
  return x < kKinkAt ? -t * (x - kKinkAt) : t * (x - kKinkAt);
}

struct Frame {
  std::array<Vec3, FrameFit::kMaxPoints> p{};
  std::array<bool, FrameFit::kMaxPoints> ok{};
};

/// A frame's 64 points 1.35 mm apart from @p first (time scaling's rows on the grid), with
/// seeded noise of @p noise_m (uniform) on the lateral position.
Frame frame_over(double first, double noise_m, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> n(-noise_m, noise_m);
  Frame f;
  for (std::size_t i = 0; i < f.p.size(); ++i) {
    const double x = first + 1.35e-3 * static_cast<double>(i);
    f.p[i] = Vec3(x, kink(x) + n(rng), 0.0);
    f.ok[i] = true;
  }
  return f;
}

double at(const FrameFit& fit, double x) {
  double lateral = 0.0;
  EXPECT_TRUE(fit.at_rt(x, lateral)) << x;
  return lateral;
}

TEST(FrameFit, ALocalQuadraticFollowsAKinkTheFramesCubicRounds) {
  for (unsigned seed = 1; seed <= 5; ++seed) {
    const Frame f = frame_over(kKinkAt - 0.04, 2e-5, seed);
    FrameFit cubic;
    ASSERT_TRUE(cubic.fit_rt(f.p, f.ok, 3, kKinkAt));
    FrameFit local;
    ASSERT_TRUE(local.fit_rt(f.p, f.ok, 3, kKinkAt, 0.008));
    // At the vertex: a quadratic's least-squares fit to |x| over +-h is h x 0.19 x the half
    // slope change with even weights (0.33 mm for +-8 mm), less with tricube ones (0.25 mm); the
    // frame's cubic rounds the corner over 86 mm.
    EXPECT_LT(std::abs(at(local, kKinkAt) - kink(kKinkAt)), 0.4e-3) << seed;
    EXPECT_GT(std::abs(at(cubic, kKinkAt) - kink(kKinkAt)), 1.0e-3) << seed;
    // A window's width from the corner the local fit is the straight line again, to the noise.
    for (const double d : {-0.03, -0.015, 0.01, 0.03}) {
      EXPECT_LT(std::abs(at(local, kKinkAt + d) - kink(kKinkAt + d)), 3e-5) << seed << " " << d;
    }
  }
}

TEST(FrameFit, WhereTheWindowHasTooFewPointsItIsTheFramesPolynomialOrNothing) {
  Frame f = frame_over(0.3, 0.0, 1);  // x 0.3 .. 0.385, on the first straight
  for (std::size_t i = 20; i < 40; ++i) {
    f.ok[i] = false;  // a 27 mm cover over x 0.327 .. 0.353
  }
  FrameFit cubic;
  ASSERT_TRUE(cubic.fit_rt(f.p, f.ok, 3, 0.34));
  FrameFit local;
  ASSERT_TRUE(local.fit_rt(f.p, f.ok, 3, 0.34, 0.008));
  // Over the cover and beyond the frame's last point: the polynomial, exactly.
  for (const double x : {0.34, 0.3865}) {
    EXPECT_DOUBLE_EQ(at(local, x), at(cubic, x)) << x;
  }
  // Without a polynomial (control.smoothing_degree -1) there is none: the caller takes the
  // points as measured.
  FrameFit only_local;
  ASSERT_TRUE(only_local.fit_rt(f.p, f.ok, -1, 0.34, 0.008));
  double lateral = 0.0;
  EXPECT_FALSE(only_local.at_rt(0.34, lateral));
  EXPECT_TRUE(only_local.at_rt(0.31, lateral));
  EXPECT_NEAR(lateral, kink(0.31), 1e-12);  // a straight line is a quadratic
  // Rows 14 mm apart (sim-paper's fixed profile): never six in a window, the polynomial only.
  Frame sparse;
  for (std::size_t i = 0; i < 8; ++i) {
    const double x = 0.3 + 0.014 * static_cast<double>(i);
    sparse.p[i] = Vec3(x, kink(x), 0.0);
    sparse.ok[i] = true;
  }
  FrameFit none;
  none.fit_rt(std::span<const Vec3>(sparse.p.data(), 8), std::span<const bool>(sparse.ok.data(), 8),
              -1, 0.35, 0.008);
  for (double x = 0.3; x < 0.4; x += 0.001) {
    EXPECT_FALSE(none.at_rt(x, lateral)) << x;
  }
}

}  // namespace
}  // namespace linetrack::control
