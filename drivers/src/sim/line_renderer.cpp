#include "linetrack/drivers/sim/line_renderer.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace linetrack::drivers::sim {
namespace {

std::uint64_t splitmix64(std::uint64_t x) noexcept {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30U)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27U)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31U);
}

/// Index into the noise table for one pixel: a hash of (seed, frame, row, column).
std::size_t noise_index(std::uint64_t seed, std::uint64_t frame, std::uint64_t row,
                        std::uint64_t column) noexcept {
  const std::uint64_t h =
      splitmix64(seed ^ splitmix64(frame * 0x100000001B3ULL ^ splitmix64((row << 16U) + column)));
  return static_cast<std::size_t>(h & (kNoiseTableSize - 1));
}

/// Integral of the blurred box profile 0.5*(erf((d+w/2)/(sqrt2 s)) - erf((d-w/2)/(sqrt2 s))).
double erf_integral(double x) noexcept {
  return x * std::erf(x) + std::exp(-x * x) / std::sqrt(std::numbers::pi);
}

/// Mean coverage of the cable over signed distances [d0, d1] (m), blur s (m), width w (m).
double coverage(double d0, double d1, double w, double s) noexcept {
  const double k = 1.0 / (std::sqrt(2.0) * s);
  if (std::abs(d1 - d0) < 1e-12) {
    return 0.5 * (std::erf((d0 + 0.5 * w) * k) - std::erf((d0 - 0.5 * w) * k));
  }
  const double f = (erf_integral((d1 + 0.5 * w) * k) - erf_integral((d0 + 0.5 * w) * k)) -
                   (erf_integral((d1 - 0.5 * w) * k) - erf_integral((d0 - 0.5 * w) * k));
  return 0.5 * f / (k * (d1 - d0));
}

}  // namespace

LineRenderer::LineRenderer(const LineCurve& curve, const vision::Intrinsics& intrinsics,
                           const RenderConfig& config)
    : curve_(curve), intrinsics_(intrinsics), config_(config), noise_(kNoiseTableSize) {
  reseed(config_.seed);
}

void LineRenderer::reseed(std::uint64_t seed) {
  config_.seed = seed;
  // Standard normal samples (Box-Muller on splitmix64 output), drawn once per seed.
  for (std::size_t i = 0; i < kNoiseTableSize; i += 2) {
    const std::uint64_t h = splitmix64(config_.seed * 0x9E3779B97F4A7C15ULL + i);
    const double u1 = (static_cast<double>(h >> 40U) + 0.5) / 16777216.0;  // (0, 1)
    const double u2 = static_cast<double>((h >> 16U) & 0xFFFFFFULL) / 16777216.0;
    const double r = std::sqrt(-2.0 * std::log(u1));
    noise_[i] = r * std::cos(2.0 * std::numbers::pi * u2);
    noise_[i + 1] = r * std::sin(2.0 * std::numbers::pi * u2);
  }
}

void LineRenderer::render_row_rt(const ExposurePoses& poses, std::uint64_t frame_id, int row,
                                 std::span<std::uint8_t> out) const noexcept {
  const int width = static_cast<int>(out.size());
  // Pass 1 marks the pixels near a crossing of the cable for any exposure sample; pass 2 gives
  // those the exact mean coverage and every pixel its noise. All other pixels are background.
  constexpr std::size_t kMaxWidth = 4096;
  std::array<bool, kMaxWidth> touched{};
  const int n_px = std::min(width, static_cast<int>(kMaxWidth));
  const double eta = intrinsics_.eta_of(row);
  struct PlanePoint {
    double x;
    double y;
    double depth;
  };
  auto plane_point = [&](const control::Pose& cam, double u) {
    const control::Vec3 d = cam.linear() * control::Vec3(intrinsics_.xi_of(u), eta, 1.0);
    const double lambda = -cam.translation().z() / d.z();
    return PlanePoint{cam.translation().x() + lambda * d.x(),
                      cam.translation().y() + lambda * d.y(), lambda};
  };
  for (std::size_t m = 0; m < poses.count; ++m) {
    const control::Pose& cam = poses.camera_in_work[m];
    constexpr int kCoarse = 8;
    double prev_f = 0.0;
    int prev_u = -1;
    for (int u = 0; u <= n_px - 1 + kCoarse; u += kCoarse) {
      const int uu = std::min(u, n_px - 1);
      const PlanePoint pp = plane_point(cam, uu);
      const double f = pp.y - curve_.y_rt(pp.x);
      if (prev_u >= 0 && (f == 0.0 || (f > 0.0) != (prev_f > 0.0))) {
        const PlanePoint mid = plane_point(cam, 0.5 * (prev_u + uu));
        const double px_m = mid.depth / intrinsics_.fx_px;
        const double s_m = std::max(1e-6, config_.blur_sigma_px * px_m);
        const double slope = curve_.slope_rt(mid.x);
        const double cos_t = 1.0 / std::sqrt(1.0 + slope * slope);
        const double reach_m = 0.5 * config_.line_width_m + 6.0 * s_m + px_m;
        const int half = static_cast<int>(std::ceil(reach_m / (px_m * std::max(cos_t, 0.2)))) + 2;
        for (int p = std::max(0, prev_u - half); p <= std::min(n_px - 1, uu + half); ++p) {
          touched[static_cast<std::size_t>(p)] = true;
        }
      }
      prev_f = f;
      prev_u = uu;
    }
  }
  const double contrast = config_.background - config_.line_grey;
  const bool noise_free = config_.noise_sigma == 0.0;
  const auto background =
      static_cast<std::uint8_t>(std::clamp(config_.background + 0.5, 0.0, 255.0));
  for (int p = 0; p < n_px; ++p) {
    if (noise_free && !touched[static_cast<std::size_t>(p)]) {
      out[static_cast<std::size_t>(p)] = background;  // no floating point: cheap under emulation
      continue;
    }
    double cov = 0.0;
    if (touched[static_cast<std::size_t>(p)]) {
      double sum = 0.0;
      for (std::size_t m = 0; m < poses.count; ++m) {
        const PlanePoint a = plane_point(poses.camera_in_work[m], p - 0.5);
        const PlanePoint b = plane_point(poses.camera_in_work[m], p + 0.5);
        const double s_m = std::max(1e-6, config_.blur_sigma_px * a.depth / intrinsics_.fx_px);
        sum += coverage(curve_.signed_distance_rt(a.x, a.y), curve_.signed_distance_rt(b.x, b.y),
                        config_.line_width_m, s_m);
      }
      cov = sum / static_cast<double>(poses.count);
    }
    const double noise =
        noise_free ? 0.0
                   : noise_[noise_index(config_.seed, frame_id, static_cast<std::uint64_t>(row),
                                        static_cast<std::uint64_t>(p))];
    const double v = config_.background - contrast * cov + config_.noise_sigma * noise;
    out[static_cast<std::size_t>(p)] = static_cast<std::uint8_t>(std::clamp(v + 0.5, 0.0, 255.0));
  }
}

double LineRenderer::line_column(const control::Pose& camera_in_work, double row) const noexcept {
  const double eta = intrinsics_.eta_of(row);
  auto f = [&](double u) {
    const control::Vec3 d = camera_in_work.linear() * control::Vec3(intrinsics_.xi_of(u), eta, 1.0);
    const double lambda = -camera_in_work.translation().z() / d.z();
    const double x = camera_in_work.translation().x() + lambda * d.x();
    const double y = camera_in_work.translation().y() + lambda * d.y();
    return curve_.signed_distance_rt(x, y);
  };
  double a = -0.5;
  double b = intrinsics_.width_px - 0.5;
  double fa = f(a);
  const double fb = f(b);
  if ((fa > 0.0) == (fb > 0.0)) {
    return -1.0;
  }
  for (int it = 0; it < 60; ++it) {
    const double mid = 0.5 * (a + b);
    const double fm = f(mid);
    if ((fm > 0.0) == (fa > 0.0)) {
      a = mid;
      fa = fm;
    } else {
      b = mid;
    }
  }
  return 0.5 * (a + b);
}

}  // namespace linetrack::drivers::sim
