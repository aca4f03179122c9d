#pragma once
/// @file
/// The calibration parameters the cycle reads each step (paper sec. 2: dk, dalpha, dm).

#include <cstdint>

namespace linetrack::control {

/// Corrections applied by the camera module. All zero means the nominal calibration.
/// Published by the adaptation (issue "Adaptation"); the loop only reads it.
struct CalibrationParams {
  /// Exposure time minus trigger stamp (s); paper's dk times the period.
  double time_offset_s = 0.0;
  /// Relative scale error of the imaging (paper's dm): true distance = (1 + dm) x nominal.
  double scale_error = 0.0;
  /// Rotation of the camera about its optical axis w.r.t. the nominal hand-eye (paper's dalpha).
  double optical_axis_rotation_rad = 0.0;
  /// Increases with every published set; 0 is the nominal set.
  std::uint64_t version = 0;
};

}  // namespace linetrack::control
