#include "linetrack/drivers/sim/line_renderer.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include "splitmix64.hpp"

namespace linetrack::drivers::sim {
namespace {

using detail::splitmix64;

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
/// Beyond |x| = 6 it is |x| to the last bit (erf rounds to 1, the exp term is below half an ulp of
/// |x|): returned as such, which spares the far pixels' exp and its underflow path (profiled:
/// 17 % of sim-fast's run time with the surface's effects on).
constexpr double kErfIntegralLinear = 6.0;

double erf_integral(double x) noexcept {
  if (std::abs(x) > kErfIntegralLinear) {
    return std::abs(x);
  }
  return x * std::erf(x) + std::exp(-x * x) / std::sqrt(std::numbers::pi);
}

/// erf_integral on [0, 6] by cubic Hermite interpolation between tabled values and slopes (its
/// slope is erf): |error| <= h^4 / 384 max|4th derivative| = 3.5e-10 at h = 1/64, below the
/// 1.5e-7 of the Abramowitz & Stegun erf it replaced, and no exp per call (the exp was the
/// rendering's largest cost: profiled, some 30 % of sim-fast's run time).
class ErfIntegralTable {
 public:
  static constexpr int kPerUnit = 64;
  static constexpr int kNodes = static_cast<int>(kErfIntegralLinear) * kPerUnit + 1;

  ErfIntegralTable() noexcept {
    for (int i = 0; i < kNodes; ++i) {
      const double x = static_cast<double>(i) / kPerUnit;
      nodes_[static_cast<std::size_t>(i)] = {erf_integral(x), std::erf(x) / kPerUnit};
    }
  }

  [[nodiscard]] double operator()(double x) const noexcept {
    const double ax = std::abs(x);
    if (!(ax < kErfIntegralLinear)) {
      return ax;  // erf_integral is |x| there (and NaN stays NaN)
    }
    const double f = ax * kPerUnit;
    const auto i = static_cast<std::size_t>(f);
    const double s = f - static_cast<double>(i);
    const Node& a = nodes_[i];
    const Node& b = nodes_[i + 1];
    const double s2 = s * s;
    const double s3 = s2 * s;
    return (2.0 * s3 - 3.0 * s2 + 1.0) * a.value + (s3 - 2.0 * s2 + s) * a.slope_h +
           (3.0 * s2 - 2.0 * s3) * b.value + (s3 - s2) * b.slope_h;
  }

 private:
  struct Node {
    double value;
    double slope_h;  // erf(x) h
  };
  std::array<Node, static_cast<std::size_t>(kNodes)> nodes_{};
};

// Built before main: no initialisation guard on the loop's path.
const ErfIntegralTable tabled_erf_integral;

/// Mean coverage of the cable over signed distances [d0, d1] (m), blur s (m), width w (m).
double coverage(double d0, double d1, double w, double s) noexcept {
  const double k = 1.0 / (std::sqrt(2.0) * s);
  if (std::abs(d1 - d0) < 1e-12) {
    return 0.5 * (std::erf((d0 + 0.5 * w) * k) - std::erf((d0 - 0.5 * w) * k));
  }
  // The table's error is divided by k (d1 - d0): across a pixel (k (d1 - d0) ~ 1 here) it
  // stays below 1e-8 of the contrast; a pixel whose edges lie nearly at the same distance (the
  // cable along the row) takes the exact functions.
  if (k * std::abs(d1 - d0) > 0.05) {
    const double f =
        (tabled_erf_integral((d1 + 0.5 * w) * k) - tabled_erf_integral((d0 + 0.5 * w) * k)) -
        (tabled_erf_integral((d1 - 0.5 * w) * k) - tabled_erf_integral((d0 - 0.5 * w) * k));
    return 0.5 * f / (k * (d1 - d0));
  }
  const double f = (erf_integral((d1 + 0.5 * w) * k) - erf_integral((d0 + 0.5 * w) * k)) -
                   (erf_integral((d1 - 0.5 * w) * k) - erf_integral((d0 - 0.5 * w) * k));
  return 0.5 * f / (k * (d1 - d0));
}

/// Whether the pixel [d0, d1] lies beyond the reach of a cable of half width @p half_w and blur
/// @p s on one side: where erf_integral is linear in all four of coverage()'s arguments, whose
/// differences then cancel (coverage 0 but for rounding): not computed.
bool beyond(double d0, double d1, double half_w, double s) noexcept {
  const double reach = half_w + kErfIntegralLinear * std::sqrt(2.0) * s;
  return (d0 > reach && d1 > reach) || (d0 < -reach && d1 < -reach);
}

constexpr double kGlintLength = 0.002;     // m along the cable
constexpr double kGlintWidthShare = 0.33;  // of the cable's width
constexpr double kGlintGain = 2.0;         // the glint's radiance over the plane's
constexpr double kTextureFeature = 0.003;  // m: the cable's texture
constexpr double kWidthFeature = 0.025;    // m: its width variation
constexpr std::uint64_t kTextureSalt = 0x5EED0003ULL;
constexpr std::uint64_t kWidthSalt = 0x5EED0004ULL;
constexpr double kTrackMargin = 0.5;  // m beyond the curve's ends where its texture is tabled

}  // namespace

LineRenderer::LineRenderer(const LineCurve& curve, const vision::Intrinsics& intrinsics,
                           const RenderConfig& config)
    : curve_(curve),
      intrinsics_(intrinsics),
      config_(config),
      texture_(config.background_texture),
      glints_(curve, config.glints_per_m, kGlintLength),
      cable_texture_(kTextureFeature, kTextureSalt, curve.x_min() - kTrackMargin,
                     curve.x_max() + kTrackMargin),
      cable_width_(kWidthFeature, kWidthSalt, curve.x_min() - kTrackMargin,
                   curve.x_max() + kTrackMargin),
      noise_(kNoiseTableSize) {
  for (std::size_t c = 0; c < config_.crossing_count; ++c) {
    const Crossing& k = config_.crossings[c];
    crossing_lines_[c] =
        CrossingLine{k.x_m, curve_.y_rt(k.x_m), -std::sin(k.angle_rad), std::cos(k.angle_rad)};
  }
  // The farthest image corner from the principal point: where the vignetting is full.
  const double cx = intrinsics_.cx_px;
  const double cy = intrinsics_.cy_px;
  const double rx = std::max(cx + 0.5, intrinsics_.width_px - 0.5 - cx);
  const double ry = std::max(cy + 0.5, intrinsics_.height_px - 0.5 - cy);
  corner2_ = rx * rx + ry * ry;
  // The irradiance (1 - V (dx^2 + dy^2) / corner^2) (1 + G dx / width) by column: the row's
  // part is one multiply-add per pixel.
  const auto w = static_cast<std::size_t>(std::max(intrinsics_.width_px, 0));
  column_gain_.resize(w);
  column_tilt_.resize(w);
  for (std::size_t u = 0; u < w; ++u) {
    const double dx = static_cast<double>(u) - cx;
    column_tilt_[u] = 1.0 + config_.illumination_gradient * dx / intrinsics_.width_px;
    column_gain_[u] = (1.0 - config_.vignetting * dx * dx / corner2_) * column_tilt_[u];
  }
  if (!intrinsics_.distortion.none()) {
    // Every pixel's edges and centre undistorted once (the Newton steps would dominate the
    // rendering): u = (k - 1) / 2 for k = 0 .. 2 width + 1, per row.
    lens_stride_ = 2 * w + 2;
    const auto h = static_cast<std::size_t>(std::max(intrinsics_.height_px, 0));
    lens_xi_.resize(lens_stride_ * h);
    lens_eta_.resize(lens_stride_ * h);
    // Each from its two left neighbours' rays extrapolated (off by some 1e-7: one or two Newton
    // steps instead of five), where those inverted.
    for (std::size_t v = 0; v < h; ++v) {
      int inverted = 0;            // of the last entries in a row
      std::array<double, 2> x1{};  // the last entry's ray
      std::array<double, 2> x2{};  // the one before
      for (std::size_t k = 0; k < lens_stride_; ++k) {
        const double u = (static_cast<double>(k) - 1.0) * 0.5;
        const std::size_t at = v * lens_stride_ + k;
        const double xd = intrinsics_.xi_of(u);
        const double yd = intrinsics_.eta_of(static_cast<double>(v));
        double x = inverted >= 2 ? 2.0 * x1[0] - x2[0] : inverted == 1 ? x1[0] : xd;
        double y = inverted >= 2 ? 2.0 * x1[1] - x2[1] : inverted == 1 ? x1[1] : yd;
        const bool ok = intrinsics_.distortion.undistort_from(xd, yd, x, y) ||
                        intrinsics_.distortion.undistort(xd, yd, x, y);
        inverted = ok ? inverted + 1 : 0;
        x2 = x1;
        x1 = {x, y};
        lens_xi_[at] = static_cast<float>(ok ? x : xd);
        lens_eta_[at] = static_cast<float>(ok ? y : yd);
      }
    }
  }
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
  render_row_rt(poses, frame_id, row, out, 0, static_cast<int>(out.size()));
}

void LineRenderer::render_row_rt(const ExposurePoses& poses, std::uint64_t frame_id, int row,
                                 std::span<std::uint8_t> out, int begin, int end) const noexcept {
  const int width = static_cast<int>(out.size());
  // Pass 1 marks the pixels a cable can reach for any exposure sample; pass 2 gives those the
  // exact mean coverage and every pixel its noise. All other pixels are the plane.
  constexpr std::size_t kMaxWidth = 4096;
  const int n_px = std::min(width, static_cast<int>(kMaxWidth));
  std::array<bool, kMaxWidth> touched;  // NOLINT(cppcoreguidelines-pro-type-member-init): n_px set
  std::fill_n(touched.begin(), n_px, false);
  auto mark = [&](double from, double to) {
    const int lo = std::max(0, static_cast<int>(std::floor(from)));
    const int hi = std::min(n_px - 1, static_cast<int>(std::ceil(to)));
    for (int p = lo; p <= hi; ++p) {
      touched[static_cast<std::size_t>(p)] = true;
    }
  };
  struct PlanePoint {
    double x;
    double y;
    double depth;
  };
  // The ray of a point of the row through the lens (its distortion inverted) onto the plane.
  // Where the lens model does not invert (far outside a real lens' field) the ray is taken
  // through the pinhole: such a pixel is not one a consistent configuration shows.
  const bool lens = !lens_xi_.empty() && row >= 0 && row < intrinsics_.height_px;
  const std::size_t lens_row = lens ? static_cast<std::size_t>(row) * lens_stride_ : 0;
  auto plane_point = [&](const control::Pose& cam, double u) {
    double xi = 0.0;
    double eta = 0.0;
    // The rows' rays through the lens at whole and half columns: from the table (built once).
    const double k2 = 2.0 * u + 1.0;
    if (lens && k2 >= 0.0 && k2 < static_cast<double>(lens_stride_) && k2 == std::floor(k2)) {
      const std::size_t at = lens_row + static_cast<std::size_t>(k2);
      xi = static_cast<double>(lens_xi_[at]);
      eta = static_cast<double>(lens_eta_[at]);
    } else if (!intrinsics_.normalised_of(u, row, xi, eta)) {
      xi = intrinsics_.xi_of(u);
      eta = intrinsics_.eta_of(row);
    }
    const control::Vec3 d = cam.linear() * control::Vec3(xi, eta, 1.0);
    const double lambda = -cam.translation().z() / d.z();
    return PlanePoint{cam.translation().x() + lambda * d.x(),
                      cam.translation().y() + lambda * d.y(), lambda};
  };
  const std::size_t crossings = config_.crossing_count;
  auto across = [&](std::size_t c, const PlanePoint& q) {
    const CrossingLine& l = crossing_lines_[c];
    return l.nx * (q.x - l.px) + l.ny * (q.y - l.py);  // signed distance from crossing c
  };
  // The row is sampled on a fixed grid: every kCoarse columns and its last pixel. Between two
  // neighbouring samples each cable's signed distance is close to linear along the row (the
  // row's trace on the plane is close to a line, a cable close to straight over 3 mm: off by
  // some 1e-5 m at 10 /m curvature, a pixel's margin is 4e-4), so the pixels within a cable's
  // reach are found from the interval's two samples. A pixel's mark thus depends only on the
  // samples beside it: a window is marked from the samples around it alone, as the whole row's
  // render marks it.
  constexpr int kCoarse = 16;
  const int grid_last = n_px <= 1 ? 0 : (n_px - 2) / kCoarse + 1;  // sample grid_last: n_px - 1
  auto grid_u = [&](int k) { return std::min(k * kCoarse, n_px - 1); };
  const double widest_m = config_.line_width_m * (1.0 + config_.width_variation);
  struct Sample {
    double u;
    double px_m;  // a pixel's size on the plane there
    double d;     // signed distance from the followed cable
    std::array<double, kMaxCrossings> g;
  };
  auto sample = [&](const control::Pose& cam, int k) {
    Sample q{};
    q.u = grid_u(k);
    const PlanePoint pp = plane_point(cam, q.u);
    q.px_m = pp.depth / intrinsics_.fx_px;
    double t = pp.x;
    q.d = curve_.signed_distance_rt(pp.x, pp.y, t);
    for (std::size_t c = 0; c < crossings; ++c) {
      q.g[c] = across(c, pp);
    }
    return q;
  };
  // The pixels of [a.u, b.u] where the distance, linear between a's and b's, is within reach,
  // and a pixel beyond on each side (a pixel reaches half a pixel past its centre).
  auto mark_within = [&](double ua, double va, double ub, double vb, double reach) {
    if (va == vb) {
      if (std::abs(va) < reach) {
        mark(ua - 0.5, ub + 0.5);
      }
      return;
    }
    const double r0 = ua + (ub - ua) * (-reach - va) / (vb - va);
    const double r1 = ua + (ub - ua) * (reach - va) / (vb - va);
    const double lo = std::max(ua, std::min(r0, r1));
    const double hi = std::min(ub, std::max(r0, r1));
    if (lo <= hi) {
      mark(lo - 0.5, hi + 0.5);
    }
  };
  // Marks from the intervals between samples k0 .. k1 (k0 < k1) of every exposure sample.
  auto mark_grid = [&](int k0, int k1) {
    for (std::size_t m = 0; m < poses.count; ++m) {
      const control::Pose& cam = poses.camera_in_work[m];
      Sample a = sample(cam, k0);
      for (int k = k0 + 1; k <= k1; ++k) {
        const Sample b = sample(cam, k);
        const double px_m = std::max(a.px_m, b.px_m);
        const double s_m = std::max(1e-6, config_.blur_sigma_px * px_m);
        // The blurred edge's reach (6 sigma: the coverage beyond is below 1e-9) and half a
        // pixel's margin for the distance's nonlinearity between the samples.
        mark_within(a.u, a.d, b.u, b.d, 0.5 * widest_m + 6.0 * s_m + 0.5 * px_m);
        for (std::size_t c = 0; c < crossings; ++c) {
          mark_within(a.u, a.g[c], b.u, b.g[c],
                      0.5 * config_.line_width_m + 6.0 * s_m + 0.5 * px_m);
        }
        a = b;
      }
    }
  };
  // The window's samples: an interval [u_k, u_k+1] marks within [u_k - 1, u_k+1 + 1].
  const int first = std::clamp(begin, 0, n_px);
  const int last = std::clamp(end, first, n_px);  // one past
  int k_lo = std::max(0, (first - 2) / kCoarse - 1);
  const int k_hi = std::min(grid_last, (last + 2) / kCoarse + 1);
  if (k_hi > k_lo) {
    mark_grid(k_lo, k_hi);
  }
  // Where pass 2 starts: a band of touched pixels is computed from its start (each pixel's left
  // edge and Newton start are its left neighbour's), so one reaching into the window is taken
  // from there and its pixels come out as in the whole row's render. Its start's marks need the
  // samples to its left: taken in steps of kExtend intervals. A pixel is marked for good from
  // u_k_lo + 2 on (the interval before k_lo marks up to u_k_lo + 1).
  constexpr int kExtend = 8;
  int from = first;
  while (from > 0 && from < n_px && touched[static_cast<std::size_t>(from)]) {
    if (k_lo > 0 && from - 1 < grid_u(k_lo) + 2) {
      const int k_new = std::max(0, k_lo - kExtend);
      mark_grid(k_new, k_lo);
      k_lo = k_new;
      continue;
    }
    if (!touched[static_cast<std::size_t>(from - 1)]) {
      break;
    }
    --from;
  }
  // The plane under the window at the grid's samples of the first exposure sample: the plane's
  // texture is read at each pixel's point interpolated between them (features of millimetres,
  // a pixel about half of one: the interpolation's error is far below a feature's size).
  const bool textured = !texture_.none() && grid_last >= 1;
  constexpr std::size_t kMaxSamples = kMaxWidth / kCoarse + 2;
  std::array<double, kMaxSamples> sample_x;  // NOLINT(cppcoreguidelines-pro-type-member-init)
  std::array<double, kMaxSamples> sample_y;  // NOLINT(cppcoreguidelines-pro-type-member-init)
  // The samples k_tex .. around the window: pixel p lies in interval min(p / kCoarse,
  // grid_last - 1).
  const int k_tex = std::min(first / kCoarse, std::max(grid_last - 1, 0));
  if (textured && last > first) {
    const int k_end = std::min((last - 1) / kCoarse, grid_last - 1) + 1;
    for (int k = k_tex; k <= k_end; ++k) {
      const PlanePoint pp = plane_point(poses.camera_in_work[0], grid_u(k));
      sample_x[static_cast<std::size_t>(k - k_tex)] = pp.x;
      sample_y[static_cast<std::size_t>(k - k_tex)] = pp.y;
    }
  }
  // Pass 2: the mean coverage of each touched pixel over the exposure samples (sum), and what
  // differs from a plain dark cable: its texture's grey (tex) and the glints' cover (glint).
  // Neighbouring pixels share an edge: its plane point and signed distances are computed once.
  const bool plain_cable = config_.line_texture == 0.0 && glints_.none();
  std::array<double, kMaxWidth> sum;  // NOLINT(cppcoreguidelines-pro-type-member-init): n_px set
  // (floats: grey levels and covers need no more, and the loop thread's stack is pre-faulted to
  // a bound: loop.prefault_stack_bytes)
  std::array<float, kMaxWidth> tex;    // NOLINT(cppcoreguidelines-pro-type-member-init)
  std::array<float, kMaxWidth> glint;  // NOLINT(cppcoreguidelines-pro-type-member-init)
  std::fill(sum.begin() + from, sum.begin() + last, 0.0);
  if (!plain_cable) {
    std::fill(tex.begin() + from, tex.begin() + last, 0.0F);
    std::fill(glint.begin() + from, glint.begin() + last, 0.0F);
  }
  const double contrast = config_.background - config_.line_grey;
  for (std::size_t m = 0; m < poses.count; ++m) {
    const control::Pose& cam = poses.camera_in_work[m];
    bool have_left = false;
    PlanePoint a{};
    double da = 0.0;
    std::array<double, kMaxCrossings> ga{};
    double t = 0.0;   // the closest point of the last edge
    double dt = 0.0;  // and its step from the edge before: the next Newton start is t + dt
    for (int p = from; p < last; ++p) {
      const auto pu = static_cast<std::size_t>(p);
      if (!touched[pu]) {
        have_left = false;
        continue;
      }
      if (!have_left) {
        a = plane_point(cam, p - 0.5);
        t = a.x;
        da = curve_.signed_distance_rt(a.x, a.y, t);
        dt = 0.0;
        for (std::size_t c = 0; c < crossings; ++c) {
          ga[c] = across(c, a);
        }
        have_left = true;
      }
      const PlanePoint b = plane_point(cam, p + 0.5);
      const double t_left = t;
      t += dt;
      const double db = curve_.signed_distance_rt(b.x, b.y, t);
      dt = t - t_left;
      const double s_m = std::max(1e-6, config_.blur_sigma_px * a.depth / intrinsics_.fx_px);
      double cov = 0.0;
      if (!beyond(da, db, 0.5 * widest_m, s_m) && !covered(t)) {
        const double w = line_width_at(t);
        cov = coverage(da, db, w, s_m);
        if (!plain_cable) {
          const double g = !glints_.none() && glints_.at_rt(t)
                               ? coverage(da, db, kGlintWidthShare * w, s_m)
                               : 0.0;
          glint[pu] += static_cast<float>(g);
          if (config_.line_texture != 0.0) {
            tex[pu] += static_cast<float>(config_.line_texture * contrast *
                                          cable_texture_.at_rt(t) * (cov - g));
          }
        }
      }
      for (std::size_t c = 0; c < crossings; ++c) {
        const double gb = across(c, b);
        // Lying on the plane beside or over the followed cable: covers what is not yet covered.
        if (!beyond(ga[c], gb, 0.5 * config_.line_width_m, s_m)) {
          cov += coverage(ga[c], gb, config_.line_width_m, s_m) * (1.0 - cov);
        }
        ga[c] = gb;
      }
      sum[pu] += cov;
      a = b;
      da = db;
    }
  }
  const bool noise_free = config_.noise_sigma == 0.0;
  const NoiseWalk walk = noise_walk(config_.seed, frame_id, static_cast<std::uint64_t>(row));
  constexpr std::size_t kMask = kNoiseTableSize - 1;
  const auto count = static_cast<double>(poses.count);
  // What the scene sends a pixel (before the irradiance's gain): the plane's grey @p plane,
  // darkened by the cables' cover, plus the cable's texture and the glints' light.
  auto radiance = [&](std::size_t pu, double plane) {
    const double cov = sum[pu] / count;
    const double r = plane - (plane - config_.line_grey) * cov;
    if (plain_cable) {
      return r;
    }
    const double g = static_cast<double>(glint[pu]) / count;
    return r + static_cast<double>(tex[pu]) / count +
           (kGlintGain * config_.background - config_.line_grey) * g;
  };
  // The noise table's walk, at the window's first pixel (the walk is start + p x stride).
  std::size_t at = (walk.start + static_cast<std::size_t>(first) * walk.stride) & kMask;
  if (config_.vignetting == 0.0 && config_.illumination_gradient == 0.0 && !textured) {
    for (int p = first; p < last; ++p, at = (at + walk.stride) & kMask) {
      const auto pu = static_cast<std::size_t>(p);
      if (!touched[pu]) {
        out[pu] = plain_[at];  // no floating point: cheap under emulation too
        continue;
      }
      const double noise = noise_free ? 0.0 : noise_[at];
      out[pu] = to_pixel(radiance(pu, config_.background) + config_.noise_sigma * noise);
    }
    return;
  }
  // The irradiance of each pixel scales what the plane and the cable reflect (the noise is the
  // sensor's: not scaled).
  const double dy2 = (row - intrinsics_.cy_px) * (row - intrinsics_.cy_px);
  const double row_loss = config_.vignetting * dy2 / corner2_;
  // The plane's grey at each pixel: its texture read between the grid's samples.
  std::array<float, kMaxWidth> grey;  // NOLINT(cppcoreguidelines-pro-type-member-init)
  if (textured) {
    for (int p = first; p < last;) {
      const int kp = std::min(p / kCoarse, grid_last - 1);
      const auto k = static_cast<std::size_t>(kp - k_tex);
      const double u0 = grid_u(kp);
      const double u1 = grid_u(kp + 1);
      const double per_px = u1 > u0 ? 1.0 / (u1 - u0) : 0.0;
      const double dx = sample_x[k + 1] - sample_x[k];
      const double dy = sample_y[k + 1] - sample_y[k];
      const int stop = kp + 1 == grid_last ? last : std::min(last, (kp + 1) * kCoarse);
      for (; p < stop; ++p) {
        const double f = (static_cast<double>(p) - u0) * per_px;
        grey[static_cast<std::size_t>(p)] = static_cast<float>(
            config_.background * texture_.factor_rt(sample_x[k] + f * dx, sample_y[k] + f * dy));
      }
    }
  }
  for (int p = first; p < last; ++p, at = (at + walk.stride) & kMask) {
    const auto pu = static_cast<std::size_t>(p);
    const std::size_t c = std::min(pu, column_gain_.size() - 1);  // a row wider than the image
    const double gain = std::max(0.0, column_gain_[c] - row_loss * column_tilt_[c]);
    const double plane = textured ? static_cast<double>(grey[pu]) : config_.background;
    const double r = touched[pu] ? radiance(pu, plane) : plane;
    const double noise = noise_free ? 0.0 : noise_[at];
    out[pu] = to_pixel(gain * r + config_.noise_sigma * noise);
  }
}

double LineRenderer::line_width_at(double t) const noexcept {
  if (config_.width_variation == 0.0) {
    return config_.line_width_m;
  }
  return config_.line_width_m * (1.0 + config_.width_variation * cable_width_.at_rt(t));
}

bool LineRenderer::covered(double t) const noexcept {
  for (std::size_t g = 0; g < config_.gap_count; ++g) {
    if (t >= config_.gaps[g].begin_m && t <= config_.gaps[g].end_m) {
      return true;
    }
  }
  return false;
}

double LineRenderer::line_column(const control::Pose& camera_in_work, double row) const noexcept {
  auto f = [&](double u) {
    double xi = 0.0;
    double eta = 0.0;
    if (!intrinsics_.normalised_of(u, row, xi, eta)) {
      xi = intrinsics_.xi_of(u);
      eta = intrinsics_.eta_of(row);
    }
    const control::Vec3 d = camera_in_work.linear() * control::Vec3(xi, eta, 1.0);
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
