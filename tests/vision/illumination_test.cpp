// The vision under uneven light: vignetting and an illumination gradient scale plane and cable
// alike; the extractor's local background keeps the line's position, and where too little light
// is left the row is rejected for its contrast.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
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

const std::vector<std::array<double, 2>> kPoints{
    {-1.0, 0.0}, {0.0, 0.01}, {0.3, 0.03}, {0.6, -0.02}, {1.0, 0.0}};

struct Result {
  double rms_px = 0.0;
  int rows = 0;
  int failed = 0;
};

/// The cable swept from the image's left part to its right over @p frames, rows top to bottom.
Result sweep(const RenderConfig& rc, double reach) {
  const LineCurve curve{kPoints};
  const Intrinsics in{};
  const LineRenderer renderer(curve, in, rc);
  const LineExtractor ex{ExtractorConfig{}};
  std::vector<std::uint8_t> row(static_cast<std::size_t>(in.width_px));
  double sum2 = 0.0;
  Result r;
  for (int f = 0; f < 120; ++f) {
    const double x = 0.05 + 0.0047 * f;
    ExposurePoses poses;
    poses.camera_in_work[0] = camera_over(x, curve.y_rt(x) + reach * std::sin(0.37 * f), 0.4);
    for (int v : {10, 140, 287, 430, 565}) {
      renderer.render_row_rt(poses, static_cast<std::uint64_t>(f), v, row);
      const double truth = renderer.line_column(poses.camera_in_work[0], v);
      if (truth < 40.0 || truth > in.width_px - 41.0) {
        continue;  // the cable left the image, or its search window would
      }
      const RowMeasurement m = ex.measure_rt(row, truth + 5.0);
      if (m.status != RowStatus::kOk) {
        ++r.failed;
        continue;
      }
      sum2 += (m.column_px - truth) * (m.column_px - truth);
      ++r.rows;
    }
  }
  r.rms_px = r.rows > 0 ? std::sqrt(sum2 / r.rows) : 0.0;
  return r;
}

TEST(Illumination, VignettingAndAGradientKeepTheSubPixelPosition) {
  RenderConfig rc{};
  rc.noise_sigma = 2.0;
  const Result even = sweep(rc, 0.14);
  rc.vignetting = 0.4;
  rc.illumination_gradient = 0.3;
  const Result uneven = sweep(rc, 0.14);
  std::printf(
      "even light %.4f px RMS over %d rows; vignetting 0.4 and gradient 0.3: %.4f px over "
      "%d rows (%d failed)\n",
      even.rms_px, even.rows, uneven.rms_px, uneven.rows, uneven.failed);
  EXPECT_EQ(even.failed, 0);
  EXPECT_EQ(uneven.failed, 0);
  EXPECT_GT(uneven.rows, 500);
  EXPECT_LE(uneven.rms_px, 0.05);
  // The background as a line between the run's two sides, not a level: a level weights the
  // brighter margin more and pulls the centroid (it gave 0.045 px here, twice the even light's).
  EXPECT_LE(uneven.rms_px, 1.4 * even.rms_px);
}

// Where the light is too weak for the extractor's minimum contrast the row is rejected for
// that, never measured: strong vignetting darkens the corners below vision.min_contrast (40 of
// the 160 grey levels' contrast at full light) while the middle of the image still reads.
TEST(Illumination, RowsTooDarkAreRejectedForTheirContrast) {
  const LineCurve curve{kPoints};
  const Intrinsics in{};
  RenderConfig rc{};
  rc.vignetting = 0.9;
  const LineRenderer renderer(curve, in, rc);
  const LineExtractor ex{ExtractorConfig{}};
  std::vector<std::uint8_t> row(static_cast<std::size_t>(in.width_px));
  const double x = 0.3;
  ExposurePoses poses;
  // The cable near the image's left border (xi about -0.35).
  poses.camera_in_work[0] = camera_over(x, curve.y_rt(x) + 0.14, 0.4);
  renderer.render_row_rt(poses, 0, 3, row);
  const double corner = renderer.line_column(poses.camera_in_work[0], 3);
  ASSERT_GT(corner, 0.0);
  ASSERT_LT(corner, 60.0);
  const RowMeasurement dark = ex.measure_rt(row, corner);
  EXPECT_EQ(dark.status, RowStatus::kNoContrast) << to_string(dark.status);
  renderer.render_row_rt(poses, 0, 287, row);
  const RowMeasurement mid = ex.measure_rt(row, renderer.line_column(poses.camera_in_work[0], 287));
  EXPECT_EQ(mid.status, RowStatus::kOk) << to_string(mid.status);
}

}  // namespace
}  // namespace linetrack::vision

namespace linetrack::vision {
namespace {

// A row without the cable (covered, or beyond its end) under uneven light: the whole-row search
// the loop retries with must find no line point anywhere in it, at any row.
TEST(Illumination, ARowWithoutTheCableGivesNoLinePointUnderUnevenLight) {
  const LineCurve curve{kPoints};
  const Intrinsics in{};
  RenderConfig rc{};
  rc.vignetting = 0.3;
  rc.illumination_gradient = 0.15;
  rc.gaps[0] = drivers::sim::LineGap{-5.0, -4.9};
  rc.gaps[1] = drivers::sim::LineGap{-4.0, 5.0};  // the whole cable covered
  rc.gap_count = 2;
  const LineRenderer renderer(curve, in, rc);
  const LineExtractor ex{ExtractorConfig{}};
  std::vector<std::uint8_t> row(static_cast<std::size_t>(in.width_px));
  ExposurePoses poses;
  poses.camera_in_work[0] = camera_over(0.3, curve.y_rt(0.3), 0.4);
  int ok = 0;
  for (int v = 0; v < in.height_px; ++v) {
    renderer.render_row_rt(poses, static_cast<std::uint64_t>(v), v, row);
    const RowMeasurement m = ex.measure_rt(row, -1.0);
    if (m.status == RowStatus::kOk) {
      ++ok;
      ADD_FAILURE() << "row " << v << ": a line point at column " << m.column_px << " (width "
                    << m.width_px << ", contrast " << m.contrast << ")";
    }
  }
  EXPECT_EQ(ok, 0);
}

}  // namespace
}  // namespace linetrack::vision
