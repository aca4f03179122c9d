#pragma once
/// @file
/// Estimation of the time offset dk and the scale error dm from the test motion (paper sec. 2.1,
/// eqs. 2-6): the middle image row sees the same line point in every image, so the line position
/// computed from every image must agree.

#include <chrono>
#include <cstddef>
#include <string>
#include <vector>

#include "linetrack/control/calibration.hpp"
#include "linetrack/control/camera_module.hpp"
#include "linetrack/control/pose_history.hpp"

namespace linetrack::adapt {

/// The middle-row measurement of one frame taken during the test motion (raw image coordinates).
struct MiddleRowSample {
  std::chrono::nanoseconds trigger_stamp{0};
  double xi = 0.0;
  double eta = 0.0;
};

struct TimeScaleConfig {
  std::size_t iterations = 3;
  std::size_t min_frames = 30;
  /// An estimate is accepted only when both standard errors are below these (excitation).
  double max_se_time_offset_s = 3e-4;
  double max_se_scale_error = 3e-4;
  /// ... and the condition number of the normalised normal matrix is below this.
  double max_condition = 100.0;
};

struct TimeScaleEstimate {
  double dk_steps = 0.0;  ///< time offset in sampling steps
  double time_offset_s = 0.0;
  double scale_error = 0.0;
  double se_time_offset_s = 0.0;  ///< standard errors from the residual variance
  double se_scale_error = 0.0;
  double residual_rms_m = 0.0;
  /// Condition number of the column-normalised normal matrix (the excitation criterion).
  double condition = 0.0;
  std::size_t frames = 0;
  bool accepted = false;
  std::string reason;  ///< why it was not accepted
};

/// Least squares of eq. 5 with the unknown line position (eq. 6 eliminates it by differences;
/// keeping it as an unknown gives independent residuals), iterated: each pass evaluates the
/// camera poses at the exposure instants corrected by the previous pass, so that the linear
/// interpolation of eq. 2 (its dk term) only has to cover the remaining error.
/// @p direction: unit vector (base frame) of the motion, perpendicular to the line.
/// @p initial: calibration before the test motion (its dalpha is applied and kept).
TimeScaleEstimate estimate_time_scale(const std::vector<MiddleRowSample>& samples,
                                      const control::PoseHistory& joints,
                                      const control::CameraModule& camera,
                                      const control::Vec3& direction,
                                      std::chrono::nanoseconds period,
                                      const control::CalibrationParams& initial,
                                      const TimeScaleConfig& config);

}  // namespace linetrack::adapt
