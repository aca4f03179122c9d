#pragma once
/// @file
/// Pinhole intrinsics: pixel <-> normalised image coordinates (no lens distortion: the paper's
/// camera is calibrated [6,7] and the images are assumed rectified).

namespace linetrack::vision {

struct Intrinsics {
  int width_px = 768;
  int height_px = 576;
  double fx_px = 1000.0;
  double fy_px = 1000.0;
  double cx_px = 383.5;
  double cy_px = 287.5;

  /// Column (x) of normalised coordinate xi. RT-safe.
  [[nodiscard]] double column_of(double xi) const noexcept { return cx_px + fx_px * xi; }
  /// Row (y) of normalised coordinate eta. RT-safe.
  [[nodiscard]] double row_of(double eta) const noexcept { return cy_px + fy_px * eta; }
  [[nodiscard]] double xi_of(double column) const noexcept { return (column - cx_px) / fx_px; }
  [[nodiscard]] double eta_of(double row) const noexcept { return (row - cy_px) / fy_px; }
};

}  // namespace linetrack::vision
