#pragma once
/// @file
/// What the work plane and the cable look like beyond their mean greys: the plane's texture, the
/// cable's own texture and width along its length, its specular glints. Each pattern is fixed to
/// the plane or to the cable (the same in every frame, pass and run: a physical feature, not the
/// sensor's noise) and bounded: value noise on a hashed lattice, smooth, in [-1, 1].

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace linetrack::drivers::sim {

class LineCurve;

/// Smooth 1-D value noise in [-1, 1] at @p t with a lattice of @p feature (the features' size),
/// its lattice values hashed from @p salt. RT-safe.
[[nodiscard]] double track_noise(double t, double feature, std::uint64_t salt) noexcept;

/// track_noise(t, feature, salt) with its lattice values tabulated over [t_min, t_max] at
/// set-up: the same values, without the two hashes per call (the renderer asks at every pixel
/// near the cable). Beyond the range they are hashed as track_noise does. RT-safe.
class TrackNoise {
 public:
  TrackNoise() = default;
  TrackNoise(double feature, std::uint64_t salt, double t_min, double t_max);

  [[nodiscard]] double at_rt(double t) const noexcept;

 private:
  double feature_ = 1.0;
  std::uint64_t salt_ = 0;
  std::int64_t first_ = 0;  // the lattice index of lattice_[0]
  std::vector<double> lattice_;
};

/// The work plane's reflectance pattern (paper, wood, brushed metal): two octaves of value noise
/// with 4 mm and 1 mm features, tabulated at 0.5 mm on a periodic 0.512 m tile (4 MB, built at
/// set-up), read bilinearly.
class PlaneTexture {
 public:
  PlaneTexture() = default;
  /// @p amplitude: the reflectance varies by up to +- this fraction of its mean (0: none).
  explicit PlaneTexture(double amplitude);

  [[nodiscard]] bool none() const noexcept { return table_.empty(); }
  /// The reflectance's factor (1 + variation) at plane point (@p x, @p y). RT-safe. (Inline:
  /// the renderer reads it at every pixel of a search window.)
  [[nodiscard]] double factor_rt(double x, double y) const noexcept {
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

  static constexpr std::size_t kTile = 1024;  // table entries per side (a power of two)
  static constexpr double kCell = 0.0005;     // m per entry: the tile repeats every 0.512 m

 private:
  std::vector<float> table_;
};

/// Specular glints on the cable: short spots where its glossy top mirrors the lamp, at random
/// places along it (a Poisson process of a given rate, fixed to the cable).
class Glints {
 public:
  Glints() = default;
  /// Over the curve's whole x range, @p per_m glints per metre on average (0: none), each
  /// @p length_m long along the track.
  Glints(const LineCurve& curve, double per_m, double length_m);

  [[nodiscard]] bool none() const noexcept { return at_.empty(); }
  /// The cable's point at along-track @p t lies in a glint. RT-safe.
  [[nodiscard]] bool at_rt(double t) const noexcept;
  [[nodiscard]] const std::vector<double>& centres() const noexcept { return at_; }

 private:
  std::vector<double> at_;  // centres, sorted
  double half_ = 0.0;
};

}  // namespace linetrack::drivers::sim
