// A covered stretch of the cable: the rows that see the cover find no line (for its contrast),
// never a line point; the rows beyond the cover still measure it to sub-pixel accuracy.
#include <gtest/gtest.h>

#include <cmath>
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

TEST(LineGap, RowsOverTheCoverFindNoLineAndTheOthersStillDo) {
  const std::vector<std::array<double, 2>> points{
      {-1.0, 0.0}, {0.0, 0.01}, {0.3, 0.03}, {0.6, -0.02}, {1.0, 0.0}};
  const LineCurve curve{points};
  const Intrinsics in{};
  RenderConfig rc{};
  rc.gaps[0] = drivers::sim::LineGap{0.30, 0.34};
  rc.gap_count = 1;
  const LineRenderer renderer(curve, in, rc);
  const LineExtractor ex{ExtractorConfig{}};
  // The camera over the gap's middle: image rows run along the line (row 287 at x = 0.32,
  // 1 mm of the line per 2.5 rows at 0.4 m).
  ExposurePoses poses;
  poses.camera_in_work[0] = camera_over(0.32, curve.y_rt(0.32) + 0.01, 0.4);
  std::vector<std::uint8_t> row(static_cast<std::size_t>(in.width_px));
  int covered = 0;
  int seen = 0;
  double sum2 = 0.0;
  for (int v = 0; v < in.height_px; v += 5) {
    renderer.render_row_rt(poses, 0, v, row);
    const double truth = renderer.line_column(poses.camera_in_work[0], v);
    ASSERT_GT(truth, 0.0);
    const double x = 0.32 + (v - in.cy_px) / in.fy_px * 0.4;  // the row's point of the line
    const RowMeasurement m = ex.measure_rt(row, truth);
    if (x > 0.302 && x < 0.338) {  // well inside the cover (its edges cut a row's run)
      EXPECT_EQ(m.status, RowStatus::kNoContrast) << "row " << v << " x " << x;
      ++covered;
    } else if (x < 0.295 || x > 0.345) {
      ASSERT_EQ(m.status, RowStatus::kOk) << "row " << v << " x " << x;
      sum2 += (m.column_px - truth) * (m.column_px - truth);
      ++seen;
    }
  }
  EXPECT_GT(covered, 15);
  EXPECT_GT(seen, 80);
  EXPECT_LE(std::sqrt(sum2 / seen), 0.05);
}

}  // namespace
}  // namespace linetrack::vision
