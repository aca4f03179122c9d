#pragma once
/// @file
/// Estimation of the camera's rotation about its optical axis during the task (paper sec. 2.2,
/// eq. 15): a line point l seen ahead in the image of step k and again in the middle row of the
/// image of step l must lie at the same place; with dk and dm compensated, every such pair gives
/// one value of dalpha. The general eq. 13 also holds dk: an uncompensated time offset shifts
/// both reconstructions by the camera's motion over dk, and where that motion changes between
/// the two images (on bends) the shift difference looks like a rotation. Each equation is
/// therefore linearised in dalpha and in the time offset, and the window of equations is
/// solved jointly, the time offset as a nuisance with a prior at the calibration in use (the
/// estimator never publishes it). The fit is robust (Huber weights about a MAD scale, after a
/// gate), so rows that went wrong cannot move the estimate.

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "linetrack/control/calibration.hpp"
#include "linetrack/control/camera_module.hpp"
#include "linetrack/control/upper_level.hpp"

namespace linetrack::adapt {

struct RotationConfig {
  std::size_t window = 600;        ///< newest equations kept for the fit
  std::size_t min_equations = 60;  ///< fewer: no estimate
  double min_baseline_m = 0.02;    ///< |coefficient of dalpha| in eq. 15 (~ distance ahead)
  double outlier_gate_rad = 0.05;  ///< values farther than this from the estimate are dropped
  double max_se_rad = 2e-3;        ///< accepted only below this standard error
  /// Prior standard deviation of the time offset in the joint fit around the one in use. Small:
  /// the plain eq. 15 (dk trusted); large: dk left free where the bends determine it.
  double time_offset_prior_s = 0.02;
  /// Loop steps between the look-ahead rows (UpperLevelConfig::stride): row i of the frame of
  /// step k sees step k + i x stride. Frames are kept by step over the last kMaxLookahead + 1
  /// steps, so lookahead x stride must stay within that (checked by the configuration).
  std::size_t stride = 1;
};

/// Shift of the exposure instant for the numerical derivative of eq. 13 in the time offset.
inline constexpr double kTimeOffsetProbeS = 1e-3;

/// One frame as the estimator keeps it: the camera pose at the (corrected) exposure instant, the
/// pose kTimeOffsetProbeS later, and the raw measurements of its rows.
struct FrameRecord {
  std::int64_t step = 0;
  control::Pose camera = control::Pose::Identity();
  control::Pose camera_later = control::Pose::Identity();
  control::LookaheadRows rows;
};

/// One linearised eq. 13: value = dalpha + slope x (true time offset - time offset in use).
struct RotationEquation {
  double value_rad = 0.0;        ///< dalpha solving the equation with the time offset in use
  double slope_rad_per_s = 0.0;  ///< d value / d time offset
  double time_offset_s = 0.0;    ///< the time offset in use for this equation
  std::int64_t frame = 0;        ///< the frame l it came from
};

struct RotationEstimate {
  double rotation_rad = 0.0;
  /// Robust standard error of the rotation: residual scale (1.4826 MAD) times the fit's
  /// covariance, with the equations of one frame counted as one (they share its middle row).
  double se_rad = 0.0;
  /// The time offset the bends point to (the nuisance of the joint fit, not published): far
  /// from the one in use means the calibration of dk is off.
  double time_offset_s = 0.0;
  double se_time_offset_s = 0.0;
  std::size_t equations = 0;
  std::uint64_t rejected = 0;
  bool accepted = false;
};

class RotationEstimator {
 public:
  RotationEstimator(const control::CameraModule& camera, const RotationConfig& config);

  /// Adds frame @p f, evaluating eq. 15 for every earlier frame that measured step f.step ahead.
  /// @p current: the calibration the poses were computed with (its dalpha is refined).
  void add_frame(const FrameRecord& f, const control::CalibrationParams& current);

  [[nodiscard]] RotationEstimate estimate() const;
  /// Drops the stored frames (not the values): the next frame pairs with nothing before it.
  void forget_frames() { present_.fill(false); }

  /// eq. 13/15 linearised for the point measured at look-ahead index @p i of frame @p k and in
  /// the middle row of frame @p l, about @p current. False when the pair gives no equation.
  bool solve_eq15(const FrameRecord& k, std::size_t i, const FrameRecord& l,
                  const control::CalibrationParams& current, RotationEquation& eq) const;

 private:
  /// Lateral distance (work frame) between the line as frame k sees it around look-ahead i and
  /// the point the middle row of frame l sees, at that point's along-track position.
  double mismatch(const control::Pose& camera_k, const FrameRecord& k, std::size_t i,
                  const control::Pose& camera_l, const FrameRecord& l,
                  const control::CalibrationParams& p, bool& ok) const;
  const control::CameraModule& camera_;
  RotationConfig config_;
  std::array<FrameRecord, control::kMaxLookahead + 1> frames_{};  // by step modulo size
  std::array<bool, control::kMaxLookahead + 1> present_{};
  std::vector<RotationEquation> equations_;  // ring of config_.window
  std::size_t next_ = 0;
  std::uint64_t rejected_ = 0;
  static constexpr int kRefitFrames = 8;
  RotationEstimate gate_fit_;
  bool have_fit_ = false;
  int frames_since_fit_ = 0;
};

}  // namespace linetrack::adapt
