// The vision on a realistic surface: the plane's texture, the cable's own texture and width
// variation keep the sub-pixel position; a glint or a crossing cable never becomes a line point
// (the row is rejected for it: glint, second_line), and the rows beside them still measure.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <numeric>
#include <span>
#include <vector>

#include "camera_over.hpp"
#include "linetrack/drivers/sim/line_curve.hpp"
#include "linetrack/drivers/sim/line_renderer.hpp"
#include "linetrack/vision/intrinsics.hpp"
#include "linetrack/vision/line_extractor.hpp"
#include "linetrack/vision/width_gate.hpp"

namespace linetrack::vision {
namespace {

using drivers::sim::ExposurePoses;
using drivers::sim::LineCurve;
using drivers::sim::LineRenderer;
using drivers::sim::RenderConfig;

const std::vector<std::array<double, 2>> kPoints{
    {-1.0, 0.0}, {0.0, 0.01}, {0.3, 0.03}, {0.6, -0.02}, {1.0, 0.0}};

struct Sweep {
  double rms_px = 0.0;
  double max_px = 0.0;
  int rows = 0;
  std::array<int, kRowStatusCount> status{};
  std::vector<double> errors;  ///< of the rows measured
  std::vector<double> along;   ///< along-track x of each row's line point (beside errors)
};

/// The camera along the cable from x 0.05 to 0.6 (1.1 mm a frame), 0.4 m high and some cm to
/// its side (varying), every 23rd row of each frame read around the truth (as the loop reads
/// around its prediction) and gated by the frame's widths as the loop does (the default 0.15).
Sweep sweep(const RenderConfig& rc, double width_gate = 0.15, double glint_margin = 40.0,
            bool second_run = true) {
  const LineCurve curve{kPoints};
  const Intrinsics in{};
  const LineRenderer renderer(curve, in, rc);
  ExtractorConfig ec{};
  ec.glint_margin = glint_margin;
  ec.refuse_second_run = second_run;
  const LineExtractor ex{ec};
  std::vector<std::uint8_t> row(static_cast<std::size_t>(in.width_px));
  Sweep s;
  double sum2 = 0.0;
  for (int f = 0; f < 500; ++f) {
    const double x = 0.05 + 0.0011 * f;
    ExposurePoses poses;
    poses.camera_in_work[0] = camera_over(x, curve.y_rt(x) + 0.08 * std::sin(0.05 * f), 0.4);
    std::array<RowStatus, kMaxGatedRows> status{};
    std::array<double, kMaxGatedRows> width{};
    std::array<double, kMaxGatedRows> error{};
    std::array<double, kMaxGatedRows> along{};
    std::size_t n = 0;
    for (int v = 3; v < in.height_px && n < kMaxGatedRows; v += 23) {
      renderer.render_row_rt(poses, static_cast<std::uint64_t>(f), v, row);
      const double truth = renderer.line_column(poses.camera_in_work[0], v);
      if (truth < 40.0 || truth > in.width_px - 41.0) {
        continue;
      }
      const RowMeasurement m = ex.measure_rt(row, truth + 4.0);
      status[n] = m.status;
      width[n] = m.width_px;
      error[n] = m.column_px - truth;
      along[n] = x + (v - in.cy_px) / in.fy_px * 0.4;
      ++n;
    }
    gate_widths_rt(std::span<RowStatus>(status.data(), n), std::span<const double>(width.data(), n),
                   width_gate);
    for (std::size_t i = 0; i < n; ++i) {
      ++s.status[static_cast<std::size_t>(status[i])];
      if (status[i] != RowStatus::kOk) {
        continue;
      }
      sum2 += error[i] * error[i];
      s.max_px = std::max(s.max_px, std::abs(error[i]));
      s.errors.push_back(error[i]);
      s.along.push_back(along[i]);
      ++s.rows;
    }
  }
  s.rms_px = s.rows > 0 ? std::sqrt(sum2 / s.rows) : 0.0;
  return s;
}

int failed(const Sweep& s) { return std::accumulate(s.status.begin() + 1, s.status.end(), 0); }

TEST(Surface, ATexturedPlaneAndCableKeepTheSubPixelPosition) {
  RenderConfig rc{};
  const Sweep plain = sweep(rc);
  rc.background_texture = 0.05;
  const Sweep plane = sweep(rc);
  rc.background_texture = 0.0;
  rc.line_texture = 0.1;
  rc.width_variation = 0.1;
  const Sweep cable = sweep(rc);
  std::printf(
      "plain %.4f px RMS (%d rows); plane textured +-5 %%: %.4f px (max %.3f, %d failed); "
      "cable textured +-10 %% and its width +-10 %%: %.4f px (max %.3f, %d failed)\n",
      plain.rms_px, plain.rows, plane.rms_px, plane.max_px, failed(plane), cable.rms_px,
      cable.max_px, failed(cable));
  EXPECT_EQ(failed(plain), 0);
  EXPECT_GT(plain.rows, 5000);
  EXPECT_EQ(failed(plane), 0);
  EXPECT_EQ(failed(cable), 0);
  EXPECT_LE(plane.rms_px, 0.1);
  EXPECT_LE(cable.rms_px, 0.1);
  // The texture is there: it costs accuracy (a check that cannot pass on the plain image).
  EXPECT_GT(plane.rms_px, 1.2 * plain.rms_px);
}

TEST(Surface, AGlintIsNeverALinePoint) {
  RenderConfig rc{};
  rc.glints_per_m = 40.0;
  const Sweep s = sweep(rc);
  const LineCurve curve{kPoints};
  const LineRenderer renderer(curve, Intrinsics{}, rc);
  std::printf(
      "glints: %zu on the cable, %d rows refused for a glint, %d for a second run, %d "
      "measured, %.4f px RMS, max %.3f px\n",
      renderer.glints().centres().size(), s.status[static_cast<std::size_t>(RowStatus::kGlint)],
      s.status[static_cast<std::size_t>(RowStatus::kSecondLine)], s.rows, s.rms_px, s.max_px);
  EXPECT_GT(s.status[static_cast<std::size_t>(RowStatus::kGlint)], 20);
  EXPECT_LE(s.max_px, 0.3);  // no point pulled by a glint: a split run is off by pixels
  EXPECT_LE(s.rms_px, 0.05);
  // Without the glint test the split runs are still refused, for the second run beside them.
  const Sweep unnamed = sweep(rc, 0.15, 0.0);
  EXPECT_EQ(unnamed.status[static_cast<std::size_t>(RowStatus::kGlint)], 0);
  EXPECT_GT(unnamed.status[static_cast<std::size_t>(RowStatus::kSecondLine)],
            s.status[static_cast<std::size_t>(RowStatus::kSecondLine)] + 20);
  EXPECT_LE(unnamed.max_px, 0.3);
  // The check fails where the vision looks for none of it.
  const Sweep blind = sweep(rc, 0.0, 0.0, false);
  std::printf(
      "without the glint test: %d rows refused for a second run, max %.3f px; without "
      "any check: max %.3f px\n",
      unnamed.status[static_cast<std::size_t>(RowStatus::kSecondLine)], unnamed.max_px,
      blind.max_px);
  EXPECT_GT(blind.max_px, 1.0);
}

TEST(Surface, ACrossingCableIsNeverALinePoint) {
  RenderConfig rc{};
  rc.crossings[0] = drivers::sim::Crossing{0.2, 45.0 * std::numbers::pi / 180.0};
  rc.crossings[1] = drivers::sim::Crossing{0.45, -80.0 * std::numbers::pi / 180.0};
  rc.crossing_count = 2;
  const Sweep s = sweep(rc);
  std::printf(
      "two crossings: %d rows refused for a second run, %d for their width, %d measured, "
      "%.4f px RMS, max %.3f px\n",
      s.status[static_cast<std::size_t>(RowStatus::kSecondLine)],
      s.status[static_cast<std::size_t>(RowStatus::kBadWidth)], s.rows, s.rms_px, s.max_px);
  EXPECT_GT(s.status[static_cast<std::size_t>(RowStatus::kSecondLine)], 20);
  EXPECT_LE(s.max_px, 0.3);  // on the other cable: pixels to tens of pixels off
  // The rows away from the crossings still measure.
  int near = 0;
  for (std::size_t i = 0; i < s.along.size(); ++i) {
    near += std::abs(s.along[i] - 0.2) < 0.01 || std::abs(s.along[i] - 0.45) < 0.01 ? 1 : 0;
  }
  EXPECT_GT(s.rows, 4000);
  std::printf("%d measured rows within 10 mm of a crossing\n", near);
  EXPECT_GT(near, 100);
  // The check fails without the width gate: the rows where the two cables merge into one run.
  const Sweep ungated = sweep(rc, 0.0);
  std::printf("without the width gate: max %.3f px\n", ungated.max_px);
  EXPECT_GT(ungated.max_px, 1.0);
}

// The loop asks the simulated camera for its search windows only; the renderer then renders a
// window of a row, whose pixels must be exactly the whole row's (the rows a recording holds
// and the served cameras' frames are whole-row renders). Every effect on, motion blur, a lens,
// windows across the cable's band, a crossing and the row's ends.
TEST(Surface, AWindowOfARowIsRenderedExactlyAsTheWholeRow) {
  const LineCurve curve{kPoints};
  Intrinsics in{};
  in.distortion = Distortion{-0.12, 0.05, 0.0005, -0.0003};
  RenderConfig rc{};
  rc.background_texture = 0.05;
  rc.line_texture = 0.1;
  rc.width_variation = 0.1;
  rc.glints_per_m = 40.0;
  rc.vignetting = 0.3;
  rc.illumination_gradient = 0.15;
  rc.crossings[0] = drivers::sim::Crossing{0.2, 60.0 * std::numbers::pi / 180.0};
  rc.crossing_count = 1;
  const LineRenderer renderer(curve, in, rc);
  const auto w = static_cast<std::size_t>(in.width_px);
  std::vector<std::uint8_t> whole(w);
  std::vector<std::uint8_t> part(w);
  const LineExtractor ex{ExtractorConfig{}};
  int windows = 0;
  int measured = 0;
  int differing = 0;
  std::uint64_t touched_outside = 0;
  for (int f = 0; f < 40; ++f) {
    const double x = 0.15 + 0.003 * f;
    ExposurePoses poses;
    poses.count = 3;
    for (std::size_t m = 0; m < poses.count; ++m) {
      poses.camera_in_work[m] =
          camera_over(x + 0.0005 * static_cast<double>(m), curve.y_rt(x) + 0.01, 0.4, 0.05);
    }
    for (int row = 0; row < in.height_px; row += 37) {
      renderer.render_row_rt(poses, static_cast<std::uint64_t>(f), row, whole);
      const double c = renderer.line_column(poses.camera_in_work[0], row);
      // Around the cable, starting and ending inside its band, at the row's ends, elsewhere.
      const int cc = static_cast<int>(c);
      for (const int centre : {cc, cc + 27, cc - 30, 3, in.width_px - 5, in.width_px / 2}) {
        std::fill(part.begin(), part.end(), 0xA5);  // what was there: unspecified
        const int b = centre - 30;
        const int e = centre + 31;
        renderer.render_row_rt(poses, static_cast<std::uint64_t>(f), row, part, b, e);
        ++windows;
        // The extractor reads its window alone: the unrendered rest does not enter.
        const LineExtractor::Window win = ex.window(in.width_px, centre);
        if (centre == static_cast<int>(c) && win.first >= b && win.last < e) {
          const RowMeasurement a = ex.measure_rt(whole, centre);
          const RowMeasurement p = ex.measure_rt(part, centre);
          EXPECT_EQ(a.status, p.status);
          EXPECT_EQ(a.column_px, p.column_px);
          EXPECT_EQ(a.width_px, p.width_px);
          measured += a.status == RowStatus::kOk ? 1 : 0;
        }
        for (int u = 0; u < in.width_px; ++u) {
          const auto uu = static_cast<std::size_t>(u);
          if (u >= std::max(b, 0) && u < std::min(e, in.width_px)) {
            differing += part[uu] != whole[uu] ? 1 : 0;
          } else {
            touched_outside += part[uu] != 0xA5 ? 1 : 0;
          }
        }
      }
    }
  }
  EXPECT_EQ(windows, 40 * 16 * 6);
  EXPECT_GT(measured, 200);
  EXPECT_EQ(differing, 0);
  EXPECT_EQ(touched_outside, 0U);
}

// The renderer marks the pixels a cable can reach from samples of the row every 16 columns;
// between two of them it takes the cable's distance as linear. That must hold whatever the
// cable's angle to the row, up to a cable lying along the row (whose band starts far left of
// a window: the window's marks are then taken from samples further left). Every pixel whose
// centre lies on a cable, its whole area within the cable's core, is dark; every pixel beyond
// the blurred edges of all cables is the plane's grey; a window equals the whole row. (The
// marks of session 21's renderer, a band from the crossing of the row, missed a cable at more
// than 78 degrees to the row.)
TEST(Surface, EveryPixelOnACableIsRenderedWhateverTheCablesAngleToTheRow) {
  const LineCurve curve{kPoints};
  const Intrinsics in{};
  const double height = 0.4;
  const double px_m = height / in.fx_px;
  const double deg = std::numbers::pi / 180.0;
  int dark = 0;
  int plain = 0;
  int wrong_dark = 0;
  int wrong_plain = 0;
  int differing = 0;
  // Crossing angles to the plane's x axis: the rows run along y, so 90 degrees lies along a
  // row; yaws turn the rows towards the followed cable (1.56 rad: 0.6 degrees off it).
  for (const double angle : {30.0, 80.0, 88.0, 89.7, 90.0, -89.9}) {
    RenderConfig rc{};
    rc.noise_sigma = 0.0;
    rc.crossings[0] = drivers::sim::Crossing{0.2, angle * deg};
    rc.crossing_count = 1;
    const LineRenderer renderer(curve, in, rc);
    const double s_m = rc.blur_sigma_px * px_m;
    for (const double yaw : {0.0, 0.7, 1.4, 1.56}) {
      ExposurePoses poses;
      poses.camera_in_work[0] = camera_over(0.2, curve.y_rt(0.2) + 0.004, height, yaw);
      const control::Pose& cam = poses.camera_in_work[0];
      const auto w = static_cast<std::size_t>(in.width_px);
      std::vector<std::uint8_t> whole(w);
      std::vector<std::uint8_t> part(w);
      for (int row = 1; row < in.height_px; row += 23) {
        renderer.render_row_rt(poses, 0, row, whole);
        for (int u = 0; u < in.width_px; ++u) {
          const control::Vec3 d = cam.linear() * control::Vec3(in.xi_of(u), in.eta_of(row), 1.0);
          const double lambda = -cam.translation().z() / d.z();
          const double x = cam.translation().x() + lambda * d.x();
          const double y = cam.translation().y() + lambda * d.y();
          const double k = rc.crossings[0].angle_rad;
          const double to_crossing =
              std::abs(-std::sin(k) * (x - 0.2) + std::cos(k) * (y - curve.y_rt(0.2)));
          const double nearest = std::min(std::abs(curve.signed_distance_rt(x, y)), to_crossing);
          const std::uint8_t v = whole[static_cast<std::size_t>(u)];
          if (nearest < 0.5 * rc.line_width_m - px_m) {
            ++dark;
            wrong_dark += v > 0.5 * (rc.background + rc.line_grey) ? 1 : 0;
          } else if (nearest > 0.5 * rc.line_width_m + 6.0 * s_m + px_m) {
            ++plain;
            wrong_plain += v != static_cast<std::uint8_t>(rc.background) ? 1 : 0;
          }
        }
        for (const int centre : {40, in.width_px / 2, in.width_px - 60}) {
          std::fill(part.begin(), part.end(), 0xA5);
          renderer.render_row_rt(poses, 0, row, part, centre - 30, centre + 31);
          for (int u = centre - 30; u < centre + 31; ++u) {
            differing += part[static_cast<std::size_t>(u)] != whole[static_cast<std::size_t>(u)];
          }
        }
      }
    }
  }
  std::printf("%d pixels on a cable, %d beyond\n", dark, plain);
  EXPECT_GT(dark, 5000);
  EXPECT_GT(plain, 100000);
  EXPECT_EQ(wrong_dark, 0);
  EXPECT_EQ(wrong_plain, 0);
  EXPECT_EQ(differing, 0);
}

}  // namespace
}  // namespace linetrack::vision
