#pragma once
/// @file
/// Camera intrinsics: pixel <-> normalised image coordinates through a pinhole and the lens'
/// distortion (radial k1 k2, tangential p1 p2: the Brown-Conrady model as OpenCV writes it).
/// The controller knows the nominal distortion and undistorts the points it measures, never the
/// image (a row stays a row of pixels to search). Without distortion the mappings are the
/// pinhole's, bit for bit.

#include <chrono>
#include <cmath>

namespace linetrack::vision {

/// Lens distortion on normalised coordinates (x, y) = (xi, eta), r^2 = x^2 + y^2:
///   x_d = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2)
///   y_d = y (1 + k1 r^2 + k2 r^4) + p1 (r^2 + 2 y^2) + 2 p2 x y
struct Distortion {
  double k1 = 0.0;
  double k2 = 0.0;
  double p1 = 0.0;
  double p2 = 0.0;

  [[nodiscard]] bool none() const noexcept {
    return k1 == 0.0 && k2 == 0.0 && p1 == 0.0 && p2 == 0.0;
  }
  /// The distorted point of the ideal (x, y). RT-safe.
  void distort(double x, double y, double& xd, double& yd) const noexcept;
  /// The ideal point whose distorted image is (xd, yd): Newton on the 2x2 map from (xd, yd),
  /// to 1e-12 or 20 steps. false: no convergence (a point beyond where the map folds). RT-safe.
  bool undistort(double xd, double yd, double& x, double& y) const noexcept {
    x = xd;
    y = yd;
    return undistort_from(xd, yd, x, y);
  }
  /// The same Newton from the start given in (@p x, @p y): a neighbouring point's ideal point
  /// saves most of its steps (the renderer's table of every pixel's ray). RT-safe.
  bool undistort_from(double xd, double yd, double& x, double& y) const noexcept;
};

struct Intrinsics {
  int width_px = 768;
  int height_px = 576;
  double fx_px = 1000.0;
  double fy_px = 1000.0;
  double cx_px = 383.5;
  double cy_px = 287.5;
  Distortion distortion{};
  /// A rolling shutter: the rows are exposed this long apart (s per row, top to bottom), the
  /// principal row cy at the frame's stamp; 0: a global shutter (every row at the stamp).
  double line_time_s = 0.0;

  /// When row @p row was exposed, relative to the frame's stamp (a rolling shutter). RT-safe.
  [[nodiscard]] std::chrono::nanoseconds row_time_offset(double row) const noexcept {
    return std::chrono::nanoseconds(std::llround((row - cy_px) * line_time_s * 1e9));
  }

  // The pinhole part alone: pixel <-> distorted normalised coordinates. RT-safe.
  [[nodiscard]] double column_of(double xi) const noexcept { return cx_px + fx_px * xi; }
  [[nodiscard]] double row_of(double eta) const noexcept { return cy_px + fy_px * eta; }
  [[nodiscard]] double xi_of(double column) const noexcept { return (column - cx_px) / fx_px; }
  [[nodiscard]] double eta_of(double row) const noexcept { return (row - cy_px) / fy_px; }

  /// The pixel (column u, row v) of the ideal normalised point (xi, eta). RT-safe.
  void pixel_of(double xi, double eta, double& u, double& v) const noexcept {
    double xd = xi;
    double yd = eta;
    if (!distortion.none()) {
      distortion.distort(xi, eta, xd, yd);
    }
    u = column_of(xd);
    v = row_of(yd);
  }
  /// The ideal normalised point (xi, eta) seen at pixel (u, v); false where the lens model does
  /// not invert. RT-safe.
  bool normalised_of(double u, double v, double& xi, double& eta) const noexcept {
    if (distortion.none()) {
      xi = xi_of(u);
      eta = eta_of(v);
      return true;
    }
    return distortion.undistort(xi_of(u), eta_of(v), xi, eta);
  }
};

}  // namespace linetrack::vision
