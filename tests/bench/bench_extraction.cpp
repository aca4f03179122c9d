// Line extraction against a peer on the same rendered frames with known truth: our row-wise
// extraction (only the rows the loop reads) against the full-frame OpenCV pipeline a user would
// write (Gaussian blur + Sobel over the whole frame, then per row the strongest falling/rising
// gradient pair, each refined by a parabola). Prints time per frame and RMS error vs truth, with
// the ratios. Not a test: no assertions.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#ifdef LINETRACK_WITH_VISP
#include "visp_peer.hpp"
#endif
#include <random>
#include <vector>

#include "linetrack/drivers/sim/line_curve.hpp"
#include "linetrack/drivers/sim/line_renderer.hpp"
#include "linetrack/vision/line_extractor.hpp"

using namespace linetrack;

namespace {

control::Pose camera_over(double x, double y, double yaw) {
  control::Pose p = control::Pose::Identity();
  control::Mat3 r;
  r.col(0) = control::Vec3(0, 1, 0);
  r.col(1) = control::Vec3(1, 0, 0);
  r.col(2) = control::Vec3(0, 0, -1);
  p.linear() = Eigen::AngleAxisd(yaw, control::Vec3::UnitZ()).toRotationMatrix() * r;
  p.translation() = control::Vec3(x, y, 0.4);
  return p;
}

double parabola(double a, double b, double c) {  // vertex offset of 3 samples around b
  const double d = a - 2.0 * b + c;
  return std::abs(d) < 1e-12 ? 0.0 : 0.5 * (a - c) / d;
}

}  // namespace

int main() {
  const std::vector<std::array<double, 2>> pts{{-1.0, 0.0},  {0.0, 0.01}, {0.3, 0.03},
                                               {0.6, -0.02}, {1.0, 0.0},  {2.0, 0.01}};
  const drivers::sim::LineCurve curve(pts);
  vision::Intrinsics in;  // 768 x 576
  drivers::sim::RenderConfig rc;
  rc.noise_sigma = 2.0;
  const drivers::sim::LineRenderer renderer(curve, in, rc);
  const vision::LineExtractor ours{vision::ExtractorConfig{}};
  const int frames = 200;
  const std::vector<int> rows = {287, 306, 325, 344, 364, 383, 402, 421,
                                 440, 460, 479, 498, 517, 536, 556, 575};
  std::mt19937_64 rng(11);
  // Frame-to-frame motion small enough for a tracker (about 2.5 px laterally).
  std::uniform_real_distribution<double> jitter(-0.001, 0.001);
  double t_ours = 0.0;
  double t_cv = 0.0;
  double e2_ours = 0.0;
  double e2_cv = 0.0;
  int n = 0;
  int cv_fail = 0;
  std::vector<std::uint8_t> image(static_cast<std::size_t>(in.width_px * in.height_px));
#ifdef LINETRACK_WITH_VISP
  // ViSP: two moving-edge NURBS trackers, one per edge of the dark line; the centre is their mean.
  bench::VispPeer* visp = bench::visp_create(in.width_px, in.height_px);
  double t_visp = 0.0;
  double e2_visp = 0.0;
  int visp_fail = 0;
#endif
  for (int f = 0; f < frames; ++f) {
    const double x = 0.05 + 0.004 * f;
    drivers::sim::ExposurePoses poses;
    poses.camera_in_work[0] = camera_over(x, curve.y_rt(x) + jitter(rng), 0.3 * jitter(rng));
    for (int r = 0; r < in.height_px; ++r) {
      renderer.render_row_rt(poses, static_cast<std::uint64_t>(f), r,
                             std::span<std::uint8_t>(image.data() + r * in.width_px,
                                                     static_cast<std::size_t>(in.width_px)));
    }
    std::vector<double> truth;
    for (int r : rows) {
      truth.push_back(renderer.line_column(poses.camera_in_work[0], r));
    }
    // Ours: the rows the loop reads, searched around a prediction a few pixels off.
    const auto a0 = std::chrono::steady_clock::now();
    std::vector<double> col_ours(rows.size());
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const std::span<const std::uint8_t> row(image.data() + rows[i] * in.width_px,
                                              static_cast<std::size_t>(in.width_px));
      col_ours[i] = ours.measure_rt(row, truth[i] + 4.0).column_px;
    }
    const auto a1 = std::chrono::steady_clock::now();
    // OpenCV: whole-frame blur and gradient, then the same rows.
    const cv::Mat img(in.height_px, in.width_px, CV_8UC1, image.data());
    cv::Mat blur;
    cv::Mat dx;
    cv::GaussianBlur(img, blur, cv::Size(5, 5), 1.0);
    cv::Sobel(blur, dx, CV_32F, 1, 0, 3);
    std::vector<double> col_cv(rows.size());
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const float* g = dx.ptr<float>(rows[i]);
      int fall = 1;
      int rise = 1;
      for (int u = 1; u < in.width_px - 1; ++u) {
        if (g[u] < g[fall]) fall = u;
        if (g[u] > g[rise]) rise = u;
      }
      const double xf = fall + parabola(g[fall - 1], g[fall], g[fall + 1]);
      const double xr = rise + parabola(g[rise - 1], g[rise], g[rise + 1]);
      col_cv[i] = xr > xf ? 0.5 * (xf + xr) : -1.0;
    }
    const auto a2 = std::chrono::steady_clock::now();
#ifdef LINETRACK_WITH_VISP
    const double half_px = 0.5 * rc.line_width_m / (0.4 / in.fx_px);
    const auto v0 = std::chrono::steady_clock::now();
    if (f == 0) {
      std::vector<std::pair<double, double>> l;
      std::vector<std::pair<double, double>> r;
      for (int k = 200; k < in.height_px - 10; k += 40) {
        const double c = renderer.line_column(poses.camera_in_work[0], k);
        l.emplace_back(k, c - half_px);
        r.emplace_back(k, c + half_px);
      }
      bench::visp_init(visp, image.data(), l, r);
    } else {
      bench::visp_track(visp, image.data());
    }
    std::vector<double> col_visp(rows.size());
    for (std::size_t i = 0; i < rows.size(); ++i) {
      col_visp[i] = bench::visp_center(visp, rows[i]);
    }
    t_visp +=
        std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - v0).count();
    for (std::size_t i = 0; i < rows.size(); ++i) {
      if (col_visp[i] < 0) {
        ++visp_fail;
      } else {
        e2_visp += std::pow(col_visp[i] - truth[i], 2);
      }
    }
#endif
    t_ours += std::chrono::duration<double, std::micro>(a1 - a0).count();
    t_cv += std::chrono::duration<double, std::micro>(a2 - a1).count();
    for (std::size_t i = 0; i < rows.size(); ++i) {
      e2_ours += std::pow(col_ours[i] - truth[i], 2);
      if (col_cv[i] < 0) {
        ++cv_fail;
      } else {
        e2_cv += std::pow(col_cv[i] - truth[i], 2);
      }
      ++n;
    }
  }
  const double rms_ours = std::sqrt(e2_ours / n);
  const double rms_cv = std::sqrt(e2_cv / std::max(1, n - cv_fail));
  std::printf(
      "| method | time per frame (us) | RMS error vs truth (px) | rows |\n|---|---|---|---|\n");
  std::printf("| linetrack row-wise (16 rows) | %.1f | %.4f | %d |\n", t_ours / frames, rms_ours,
              n);
  std::printf(
      "| OpenCV blur + Sobel full frame, per-row edge pair | %.1f | %.4f | %d (%d failed) |\n",
      t_cv / frames, rms_cv, n, cv_fail);
#ifdef LINETRACK_WITH_VISP
  const double rms_visp = std::sqrt(e2_visp / std::max(1, n - visp_fail));
  std::printf(
      "| ViSP vpMeNurbs, one tracker per edge (mean of both) | %.1f | %.4f | %d (%d failed) |\n",
      t_visp / frames, rms_visp, n, visp_fail);
  bench::visp_destroy(visp);
#endif
  std::printf("\nratios (OpenCV / ours): time %.1fx, RMS error %.2fx\n", t_cv / t_ours,
              rms_cv / rms_ours);
#ifdef LINETRACK_WITH_VISP
  std::printf("ratios (ViSP / ours): time %.1fx, RMS error %.2fx\n", t_visp / t_ours,
              rms_visp / rms_ours);
#endif
  return 0;
}
