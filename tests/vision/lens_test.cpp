// The camera's lens: the distortion model, and the vision through a distorting lens (the
// renderer's truth against what the loop's undistortion gives).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "camera_over.hpp"
#include "linetrack/drivers/sim/line_curve.hpp"
#include "linetrack/drivers/sim/line_renderer.hpp"
#include "linetrack/vision/intrinsics.hpp"
#include "linetrack/vision/line_extractor.hpp"

namespace linetrack::vision {
namespace {

using drivers::sim::ExposurePoses;
using drivers::sim::LineCurve;
using drivers::sim::LineRenderer;
using drivers::sim::RenderConfig;

// A realistic 8 mm lens on a 2/3" sensor: barrel distortion, a little decentring.
constexpr Distortion kLens{-0.25, 0.10, 0.0010, -0.0008};

TEST(Distortion, KnownValueAndRoundTripOverTheField) {
  double xd = 0.0;
  double yd = 0.0;
  const Distortion radial{-0.2, 0.0, 0.0, 0.0};
  radial.distort(0.3, 0.0, xd, yd);
  EXPECT_DOUBLE_EQ(xd, 0.3 * (1.0 - 0.2 * 0.09));
  EXPECT_DOUBLE_EQ(yd, 0.0);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-0.45, 0.45);
  double worst = 0.0;
  for (int i = 0; i < 2000; ++i) {
    const double x = u(rng);
    const double y = u(rng);
    kLens.distort(x, y, xd, yd);
    double x2 = 0.0;
    double y2 = 0.0;
    ASSERT_TRUE(kLens.undistort(xd, yd, x2, y2)) << x << " " << y;
    worst = std::max({worst, std::abs(x2 - x), std::abs(y2 - y)});
  }
  EXPECT_LT(worst, 1e-10);
}

TEST(Distortion, NoneIsThePinholeBitForBit) {
  const Intrinsics in{};
  double xi = 0.0;
  double eta = 0.0;
  ASSERT_TRUE(in.normalised_of(123.25, 456.75, xi, eta));
  EXPECT_EQ(xi, in.xi_of(123.25));
  EXPECT_EQ(eta, in.eta_of(456.75));
  double u = 0.0;
  double v = 0.0;
  in.pixel_of(0.1, -0.2, u, v);
  EXPECT_EQ(u, in.column_of(0.1));
  EXPECT_EQ(v, in.row_of(-0.2));
}

/// The distance in ideal pixels (at the point's depth) of the ray through (xi, eta) from the
/// cable's centre line on the plane.
double ideal_px_off_line(const LineCurve& curve, const Intrinsics& in, const control::Pose& cam,
                         double xi, double eta) {
  const control::Vec3 d = cam.linear() * control::Vec3(xi, eta, 1.0);
  const double lambda = -cam.translation().z() / d.z();
  const double x = cam.translation().x() + lambda * d.x();
  const double y = cam.translation().y() + lambda * d.y();
  return curve.signed_distance_rt(x, y) * in.fx_px / lambda;
}

// Rendered through the lens, the line is found to sub-pixel accuracy in the distorted image
// (against the renderer's truth), and the measured pixels undistorted lie on the cable; read
// through the pinhole alone they miss it by pixels (the check fails without the undistortion).
TEST(LensDistortion, MeasuredPointsUndistortedLieOnTheCable) {
  const std::vector<std::array<double, 2>> points{
      {-1.0, 0.0}, {0.0, 0.01}, {0.3, 0.03}, {0.6, -0.02}, {1.0, 0.0}};
  const LineCurve curve{points};
  Intrinsics in{};
  in.distortion = kLens;
  RenderConfig rc{};
  rc.noise_sigma = 2.0;
  const LineRenderer renderer(curve, in, rc);
  const LineExtractor ex{ExtractorConfig{}};
  std::vector<std::uint8_t> row(static_cast<std::size_t>(in.width_px));
  double image2 = 0.0;
  double ideal2 = 0.0;
  double pinhole2 = 0.0;
  int n = 0;
  for (int f = 0; f < 120; ++f) {
    // The cable from the image's left part to its right (xi -0.3 .. 0.3), at varying phase.
    const double x = 0.05 + 0.0047 * f;
    const double offset = 0.12 * std::sin(0.37 * f);
    ExposurePoses poses;
    poses.camera_in_work[0] = camera_over(x, curve.y_rt(x) + offset, 0.4);
    for (int r : {15, 140, 287, 430, 560}) {
      renderer.render_row_rt(poses, static_cast<std::uint64_t>(f), r, row);
      const double truth = renderer.line_column(poses.camera_in_work[0], r);
      ASSERT_GT(truth, 0.0);
      const RowMeasurement m = ex.measure_rt(row, truth + 5.0);
      ASSERT_EQ(m.status, RowStatus::kOk) << to_string(m.status) << " frame " << f << " row " << r;
      image2 += (m.column_px - truth) * (m.column_px - truth);
      double xi = 0.0;
      double eta = 0.0;
      ASSERT_TRUE(in.normalised_of(m.column_px, r, xi, eta));
      const double e = ideal_px_off_line(curve, in, poses.camera_in_work[0], xi, eta);
      ideal2 += e * e;
      const double p = ideal_px_off_line(curve, in, poses.camera_in_work[0], in.xi_of(m.column_px),
                                         in.eta_of(r));
      pinhole2 += p * p;
      ++n;
    }
  }
  const double image_rms = std::sqrt(image2 / n);
  const double ideal_rms = std::sqrt(ideal2 / n);
  const double pinhole_rms = std::sqrt(pinhole2 / n);
  std::printf(
      "through the lens, %d rows: image RMS %.4f px against the renderer's truth, "
      "undistorted %.4f px off the cable, read as a pinhole %.3f px\n",
      n, image_rms, ideal_rms, pinhole_rms);
  EXPECT_LE(image_rms, 0.05);
  EXPECT_LE(ideal_rms, 0.06);
  EXPECT_GT(pinhole_rms, 2.0);
}

}  // namespace
}  // namespace linetrack::vision
