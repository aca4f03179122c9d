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

/// Where a row's pixels take their noise: a walk through the table from a start with an odd
/// stride (a full cycle: no entry twice in a row), both hashed from (seed, frame, row). Pixel p
/// takes entry start + p x stride: the same whichever rows are rendered and in what order.
struct NoiseWalk {
  std::size_t start;
  std::size_t stride;
};
NoiseWalk noise_walk(std::uint64_t seed, std::uint64_t frame, std::uint64_t row) noexcept {
  const std::uint64_t h = splitmix64(seed ^ splitmix64(frame * 0x100000001B3ULL ^ splitmix64(row)));
  return {static_cast<std::size_t>(h & (kNoiseTableSize - 1)),
          static_cast<std::size_t>((h >> 32U) & (kNoiseTableSize - 1)) | 1U};
}

std::uint8_t to_pixel(double v) noexcept {
  return static_cast<std::uint8_t>(std::clamp(v + 0.5, 0.0, 255.0));
}

/// Integral of the blurred box profile 0.5*(erf((d+w/2)/(sqrt2 s)) - erf((d-w/2)/(sqrt2 s))).
double erf_integral(double x) noexcept {
  return x * std::erf(x) + std::exp(-x * x) / std::sqrt(std::numbers::pi);
}

/// erf_integral with erf by Abramowitz & Stegun 7.1.26 (|error| <= 1.5e-7), sharing its
/// exp(-x^2) with the integral's own: one exp instead of an erf and an exp.
double erf_integral_fast(double x) noexcept {
  const double ax = std::abs(x);
  const double e = std::exp(-ax * ax);
  const double t = 1.0 / (1.0 + 0.3275911 * ax);
  const double poly =
      t *
      (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
  const double erf_abs = 1.0 - poly * e;
  return ax * erf_abs + e / std::sqrt(std::numbers::pi);  // even in x
}

/// Mean coverage of the cable over signed distances [d0, d1] (m), blur s (m), width w (m).
double coverage(double d0, double d1, double w, double s) noexcept {
  const double k = 1.0 / (std::sqrt(2.0) * s);
  if (std::abs(d1 - d0) < 1e-12) {
    return 0.5 * (std::erf((d0 + 0.5 * w) * k) - std::erf((d0 - 0.5 * w) * k));
  }
  // The fast erf's error is divided by k (d1 - d0): across a pixel (k (d1 - d0) ~ 1 here) it
  // stays below 1e-6 of the contrast, a ten-thousandth of a grey level; a pixel whose edges lie
  // nearly at the same distance (the cable along the row) takes the exact functions.
  if (k * std::abs(d1 - d0) > 0.05) {
    const double f =
        (erf_integral_fast((d1 + 0.5 * w) * k) - erf_integral_fast((d0 + 0.5 * w) * k)) -
        (erf_integral_fast((d1 - 0.5 * w) * k) - erf_integral_fast((d0 - 0.5 * w) * k));
    return 0.5 * f / (k * (d1 - d0));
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
  // A pixel the cable does not reach is background plus its noise: one byte per table entry.
  plain_.resize(kNoiseTableSize);
  for (std::size_t i = 0; i < kNoiseTableSize; ++i) {
    plain_[i] = to_pixel(config_.background + config_.noise_sigma * noise_[i]);
  }
}

void LineRenderer::render_row_rt(const ExposurePoses& poses, std::uint64_t frame_id, int row,
                                 std::span<std::uint8_t> out) const noexcept {
  const int width = static_cast<int>(out.size());
  // Pass 1 marks the pixels near a crossing of the cable for any exposure sample; pass 2 gives
  // those the exact mean coverage and every pixel its noise. All other pixels are background.
  constexpr std::size_t kMaxWidth = 4096;
  const int n_px = std::min(width, static_cast<int>(kMaxWidth));
  std::array<bool, kMaxWidth> touched;  // NOLINT(cppcoreguidelines-pro-type-member-init): n_px set
  std::fill_n(touched.begin(), n_px, false);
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
  // Pass 2: the mean coverage of each touched pixel over the exposure samples. Neighbouring
  // pixels share an edge: its plane point and signed distance are computed once.
  std::array<double, kMaxWidth> sum;  // NOLINT(cppcoreguidelines-pro-type-member-init): n_px set
  std::fill_n(sum.begin(), n_px, 0.0);
  for (std::size_t m = 0; m < poses.count; ++m) {
    const control::Pose& cam = poses.camera_in_work[m];
    bool have_left = false;
    PlanePoint a{};
    double da = 0.0;
    double t = 0.0;  // the closest point of the last edge: the next one's Newton start
    for (int p = 0; p < n_px; ++p) {
      if (!touched[static_cast<std::size_t>(p)]) {
        have_left = false;
        continue;
      }
      if (!have_left) {
        a = plane_point(cam, p - 0.5);
        t = a.x;
        da = curve_.signed_distance_rt(a.x, a.y, t);
        have_left = true;
      }
      const PlanePoint b = plane_point(cam, p + 0.5);
      const double db = curve_.signed_distance_rt(b.x, b.y, t);
      const double s_m = std::max(1e-6, config_.blur_sigma_px * a.depth / intrinsics_.fx_px);
      sum[static_cast<std::size_t>(p)] += coverage(da, db, config_.line_width_m, s_m);
      a = b;
      da = db;
    }
  }
  const double contrast = config_.background - config_.line_grey;
  const bool noise_free = config_.noise_sigma == 0.0;
  const NoiseWalk walk = noise_walk(config_.seed, frame_id, static_cast<std::uint64_t>(row));
  constexpr std::size_t kMask = kNoiseTableSize - 1;
  std::size_t at = walk.start;
  for (int p = 0; p < n_px; ++p, at = (at + walk.stride) & kMask) {
    const auto pu = static_cast<std::size_t>(p);
    if (!touched[pu]) {
      out[pu] = plain_[at];  // no floating point: cheap under emulation too
      continue;
    }
    const double cov = sum[pu] / static_cast<double>(poses.count);
    const double noise = noise_free ? 0.0 : noise_[at];
    out[pu] = to_pixel(config_.background - contrast * cov + config_.noise_sigma * noise);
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
