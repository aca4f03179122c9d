#include "linetrack/drivers/sim/surface.hpp"

#include <algorithm>
#include <cmath>

#include "linetrack/drivers/sim/line_curve.hpp"
#include "splitmix64.hpp"

namespace linetrack::drivers::sim {
namespace {

constexpr std::uint64_t kPlaneSalt = 0x5EED0001ULL;
constexpr std::uint64_t kGlintSalt = 0x5EED0002ULL;
constexpr std::size_t kTile = PlaneTexture::kTile;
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

/// 2-D value noise on a lattice of cells per tile side, periodic over the tile: the lattice's
/// values hashed once (cells^2 hashes instead of four per table entry), then read at entries.
class TileNoise {
 public:
  TileNoise(std::int64_t cells, std::uint64_t salt)
      : cells_(cells), per_(static_cast<double>(kTile) / static_cast<double>(cells)) {
    values_.resize(static_cast<std::size_t>(cells * cells));
    for (std::int64_t j = 0; j < cells; ++j) {
      for (std::int64_t i = 0; i < cells; ++i) {
        values_[static_cast<std::size_t>(j * cells + i)] = lattice(salt, i, j);
      }
    }
  }

  /// At table entry (@p u, @p v).
  [[nodiscard]] double at(std::size_t u, std::size_t v) const noexcept {
    const double fu = static_cast<double>(u) / per_;
    const double fv = static_cast<double>(v) / per_;
    const auto i = static_cast<std::int64_t>(std::floor(fu));
    const auto j = static_cast<std::int64_t>(std::floor(fv));
    const double a = smooth(fu - static_cast<double>(i));
    const double b = smooth(fv - static_cast<double>(j));
    auto value = [&](std::int64_t ii, std::int64_t jj) {
      return values_[static_cast<std::size_t>((jj % cells_) * cells_ + ii % cells_)];
    };
    const double top = (1.0 - a) * value(i, j) + a * value(i + 1, j);
    const double bottom = (1.0 - a) * value(i, j + 1) + a * value(i + 1, j + 1);
    return (1.0 - b) * top + b * bottom;
  }

 private:
  std::int64_t cells_;
  double per_;
  std::vector<double> values_;
};

}  // namespace

double track_noise(double t, double feature, std::uint64_t salt) noexcept {
  const double f = t / feature;
  const double i = std::floor(f);
  const auto k = static_cast<std::int64_t>(i);
  const double a = smooth(f - i);
  return (1.0 - a) * lattice(salt, k) + a * lattice(salt, k + 1);
}

TrackNoise::TrackNoise(double feature, std::uint64_t salt, double t_min, double t_max)
    : feature_(feature), salt_(salt) {
  if (!(feature > 0.0) || !(t_max >= t_min)) {
    return;
  }
  first_ = static_cast<std::int64_t>(std::floor(t_min / feature));
  const auto last = static_cast<std::int64_t>(std::floor(t_max / feature)) + 1;
  lattice_.reserve(static_cast<std::size_t>(last - first_ + 1));
  for (std::int64_t k = first_; k <= last; ++k) {
    lattice_.push_back(lattice(salt, k));
  }
}

double TrackNoise::at_rt(double t) const noexcept {
  const double f = t / feature_;
  const double i = std::floor(f);
  const double a = smooth(f - i);
  // Both lattice values tabled: i - first_ in [0, size - 2].
  if (i >= static_cast<double>(first_) &&
      i + 1.0 < static_cast<double>(first_) + static_cast<double>(lattice_.size())) {
    const auto j = static_cast<std::size_t>(static_cast<std::int64_t>(i) - first_);
    return (1.0 - a) * lattice_[j] + a * lattice_[j + 1];
  }
  return track_noise(t, feature_, salt_);  // beyond the table: hashed
}

PlaneTexture::PlaneTexture(double amplitude) {
  if (amplitude <= 0.0) {
    return;
  }
  table_.resize(kTile * kTile);
  const TileNoise coarse(kCoarse, kPlaneSalt);
  const TileNoise fine(kFine, kPlaneSalt + 1);
  for (std::size_t v = 0; v < kTile; ++v) {
    for (std::size_t u = 0; u < kTile; ++u) {
      const double n = 0.6 * coarse.at(u, v) + 0.4 * fine.at(u, v);  // in [-1, 1]
      table_[v * kTile + u] = static_cast<float>(1.0 + amplitude * n);
    }
  }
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
