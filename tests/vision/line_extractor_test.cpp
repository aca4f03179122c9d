#include "linetrack/vision/line_extractor.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include "camera_over.hpp"
#include "linetrack/drivers/sim/line_curve.hpp"
#include "linetrack/drivers/sim/line_renderer.hpp"

namespace linetrack::vision {
namespace {

using drivers::sim::ExposurePoses;
using drivers::sim::LineCurve;
using drivers::sim::LineRenderer;
using drivers::sim::RenderConfig;

struct Scene {
  std::vector<std::array<double, 2>> points{
      {-1.0, 0.0}, {0.0, 0.01}, {0.3, 0.03}, {0.6, -0.02}, {1.0, 0.0}};
  LineCurve curve{points};
  Intrinsics in{};
  RenderConfig rc{};
};

// Rendered rows with known truth: the sub-pixel error of the extraction at noise 2 is small.
TEST(LineExtractor, SubPixelAccuracyOnRenderedRows) {
  Scene s;
  s.rc.noise_sigma = 2.0;
  LineRenderer renderer(s.curve, s.in, s.rc);
  const LineExtractor ex{ExtractorConfig{}};
  std::vector<std::uint8_t> row(static_cast<std::size_t>(s.in.width_px));
  double sum2 = 0.0;
  int n = 0;
  for (int f = 0; f < 200; ++f) {
    // Camera over the line, a few mm off, varying along the line: the line's sub-pixel phase,
    // slope and position in the image all vary.
    const double x = 0.05 + 0.0031 * f;
    ExposurePoses poses;
    poses.camera_in_work[0] = camera_over(x, s.curve.y_rt(x) + 0.004 * std::sin(0.7 * f), 0.4, 0.0);
    for (int r : {100, 287, 450}) {
      renderer.render_row_rt(poses, static_cast<std::uint64_t>(f), r, row);
      const double truth = renderer.line_column(poses.camera_in_work[0], r);
      ASSERT_GT(truth, 0.0);
      const RowMeasurement m = ex.measure_rt(row, truth + 5.0);
      ASSERT_EQ(m.status, RowStatus::kOk) << to_string(m.status);
      sum2 += (m.column_px - truth) * (m.column_px - truth);
      ++n;
    }
  }
  const double rms = std::sqrt(sum2 / n);
  RecordProperty("rms_px", std::to_string(rms));
  std::printf("sub-pixel RMS error %.4f px over %d rows\n", rms, n);
  EXPECT_LE(rms, 0.05) << "RMS sub-pixel error over " << n << " rows";
}

TEST(LineExtractor, ReportsWhyARowFails) {
  const LineExtractor ex{ExtractorConfig{}};
  std::vector<std::uint8_t> flat(640, 200);
  EXPECT_EQ(ex.measure_rt(flat, 300.0).status, RowStatus::kNoContrast);
  std::vector<std::uint8_t> wide(640, 200);
  for (int u = 250; u < 350; ++u) {
    wide[static_cast<std::size_t>(u)] = 40;
  }
  EXPECT_EQ(ex.measure_rt(wide, -1.0).status, RowStatus::kBadWidth);
  EXPECT_EQ(ex.measure_rt(wide, 260.0).status, RowStatus::kAtWindowBorder);
  std::vector<std::uint8_t> thin(640, 200);
  thin[300] = 40;
  EXPECT_EQ(ex.measure_rt(thin, 300.0).status, RowStatus::kBadWidth);
  EXPECT_EQ(ex.measure_rt(std::span<const std::uint8_t>(), 0.0).status, RowStatus::kOutsideImage);
}

TEST(LineExtractor, SearchWindowIgnoresDistractorsOutsideIt) {
  const LineExtractor ex{ExtractorConfig{}};
  std::vector<std::uint8_t> row(640, 200);
  for (int u = 100; u < 106; ++u) {
    row[static_cast<std::size_t>(u)] = 10;  // darker distractor far away
  }
  for (int u = 400; u < 406; ++u) {
    row[static_cast<std::size_t>(u)] = 60;
  }
  const RowMeasurement m = ex.measure_rt(row, 410.0);
  ASSERT_EQ(m.status, RowStatus::kOk);
  EXPECT_NEAR(m.column_px, 402.5, 1e-9);
}

}  // namespace
}  // namespace linetrack::vision
