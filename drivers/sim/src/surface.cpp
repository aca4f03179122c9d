#include "linetrack/drivers/sim/surface.hpp"

#include <algorithm>
#include <cmath>

#include "linetrack/drivers/sim/line_curve.hpp"
#include "splitmix64.hpp"

namespace linetrack::drivers::sim {
namespace {

constexpr std::uint64_t kPlaneSalt = 0x5EED0001ULL;
constexpr std::uint64_t kGlintSalt = 0x5EED0002ULL;
constexpr std::size_t kTile = 1024;    // table entries per side (a power of two)
constexpr double kCell = 0.0005;       // m per entry: the tile repeats every 0.512 m
constexpr std::int64_t kCoarse = 128;  // 4 mm lattice cells per tile side
constexpr std::int64_t kFine = 512;    // 1 mm ones

using detail::splitmix64;

/// A lattice value in [-1, 1].
double lattice(std::uint64_t salt, std::int64_t i, std::int64_t j = 0) noexcept {
  const std::uint64_t h = splitmix64(
      salt ^ splitmix64(static_cast<std::uint64_t>(i) ^ splitmix64(static_cast<std::uint64_t>(j))));
  return static_cast<double>(h >> 11U) / 4503599627370496.0 - 1.0;  // 2^52: [0, 2) - 1
}

double smooth(double f) noexcept { return f * f * (3.0 - 2.0 * f); }

/// 2-D value noise on a lattice of @p cells per tile side, periodic over the tile, at table
/// entry (@p u, @p v).
double tile_noise(std::size_t u, std::size_t v, std::int64_t cells, std::uint64_t salt) noexcept {
  const double per = static_cast<double>(kTile) / static_cast<double>(cells);
  const double fu = static_cast<double>(u) / per;
  const double fv = static_cast<double>(v) / per;
  const auto i = static_cast<std::int64_t>(std::floor(fu));
  const auto j = static_cast<std::int64_t>(std::floor(fv));
  const double a = smooth(fu - static_cast<double>(i));
  const double b = smooth(fv - static_cast<double>(j));
  auto at = [&](std::int64_t ii, std::int64_t jj) {
    return lattice(salt, ii % cells, jj % cells);  // periodic over the tile
  };
  const double top = (1.0 - a) * at(i, j) + a * at(i + 1, j);
  const double bottom = (1.0 - a) * at(i, j + 1) + a * at(i + 1, j + 1);
  return (1.0 - b) * top + b * bottom;
}

}  // namespace

double track_noise(double t, double feature, std::uint64_t salt) noexcept {
  const double f = t / feature;
  const double i = std::floor(f);
  const auto k = static_cast<std::int64_t>(i);
  const double a = smooth(f - i);
  return (1.0 - a) * lattice(salt, k) + a * lattice(salt, k + 1);
}

PlaneTexture::PlaneTexture(double amplitude) {
  if (amplitude <= 0.0) {
    return;
  }
  table_.resize(kTile * kTile);
  for (std::size_t v = 0; v < kTile; ++v) {
    for (std::size_t u = 0; u < kTile; ++u) {
      const double n = 0.6 * tile_noise(u, v, kCoarse, kPlaneSalt) +
                       0.4 * tile_noise(u, v, kFine, kPlaneSalt + 1);  // in [-1, 1]
      table_[v * kTile + u] = static_cast<float>(1.0 + amplitude * n);
    }
  }
}

double PlaneTexture::factor_rt(double x, double y) const noexcept {
  if (table_.empty()) {
    return 1.0;
  }
  const double fx = x / kCell;
  const double fy = y / kCell;
  const double ix = std::floor(fx);
  const double iy = std::floor(fy);
  const double a = fx - ix;
  const double b = fy - iy;
  constexpr auto kMask = static_cast<std::int64_t>(kTile - 1);
  // Two's complement: & wraps negative indices onto the tile as well.
  const auto u0 = static_cast<std::size_t>(static_cast<std::int64_t>(ix) & kMask);
  const auto v0 = static_cast<std::size_t>(static_cast<std::int64_t>(iy) & kMask);
  const std::size_t u1 = (u0 + 1) & (kTile - 1);
  const std::size_t v1 = (v0 + 1) & (kTile - 1);
  const double top = (1.0 - a) * table_[v0 * kTile + u0] + a * table_[v0 * kTile + u1];
  const double bottom = (1.0 - a) * table_[v1 * kTile + u0] + a * table_[v1 * kTile + u1];
  return (1.0 - b) * top + b * bottom;
}

Glints::Glints(const LineCurve& curve, double per_m, double length_m) : half_(0.5 * length_m) {
  if (per_m <= 0.0) {
    return;
  }
  // Exponential gaps (mean 1 / per_m) from a fixed stream: the same glints in every run.
  double x = curve.x_min();
  for (std::uint64_t k = 0;; ++k) {
    const double u = (static_cast<double>(splitmix64(kGlintSalt + k) >> 11U) + 0.5) /
                     9007199254740992.0;  // 2^53: (0, 1)
    x += -std::log(u) / per_m;
    if (x > curve.x_max()) {
      break;
    }
    at_.push_back(x);
  }
}

bool Glints::at_rt(double t) const noexcept {
  const auto it = std::lower_bound(at_.begin(), at_.end(), t - half_);
  return it != at_.end() && *it <= t + half_;
}

}  // namespace linetrack::drivers::sim
