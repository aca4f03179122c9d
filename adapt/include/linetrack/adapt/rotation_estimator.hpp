#pragma once
/// @file
/// Estimation of the camera's rotation about its optical axis during the task (paper sec. 2.2,
/// eq. 15): a line point l seen ahead in the image of step k and again in the middle row of the
/// image of step l must lie at the same place; with dk and dm compensated, every such pair gives
/// one value of dalpha. The values are filtered robustly (median over a window), so rows that
/// went wrong cannot move the estimate.

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "linetrack/control/calibration.hpp"
#include "linetrack/control/camera_module.hpp"
#include "linetrack/control/upper_level.hpp"

namespace linetrack::adapt {

struct RotationConfig {
  std::size_t window = 600;        ///< newest values kept for the median
  std::size_t min_equations = 60;  ///< fewer: no estimate
  double min_baseline_m = 0.02;    ///< |coefficient of dalpha| in eq. 15 (~ distance ahead)
  double outlier_gate_rad = 0.05;  ///< values farther than this from the estimate are dropped
  double max_se_rad = 2e-3;        ///< accepted only below this standard error
};

/// One frame as the estimator keeps it: the camera pose at the (corrected) exposure instant and
/// the raw measurements of its rows.
struct FrameRecord {
  std::int64_t step = 0;
  control::Pose camera = control::Pose::Identity();
  control::LookaheadRows rows;
};

struct RotationEstimate {
  double rotation_rad = 0.0;
  double se_rad = 0.0;  ///< 1.25 x 1.4826 MAD / sqrt(frames): robust standard error of the median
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

  /// eq. 15 solved for the remaining rotation: point measured at look-ahead index @p i of
  /// frame @p k, and in the middle row of frame @p l. False when the pair gives no equation.
  bool solve_eq15(const FrameRecord& k, std::size_t i, const FrameRecord& l,
                  const control::CalibrationParams& current, double& delta) const;

 private:
  /// Lateral distance (work frame) between the line as frame k sees it around look-ahead i and
  /// the point the middle row of frame l sees, at that point's along-track position.
  double mismatch(const FrameRecord& k, std::size_t i, const FrameRecord& l,
                  const control::CalibrationParams& p, bool& ok) const;
  const control::CameraModule& camera_;
  RotationConfig config_;
  std::array<FrameRecord, control::kMaxLookahead + 1> frames_{};  // by step modulo size
  std::array<bool, control::kMaxLookahead + 1> present_{};
  std::vector<double> values_;              // absolute dalpha values, ring of config_.window
  std::vector<std::int64_t> value_frames_;  // the frame l each value came from
  std::size_t next_ = 0;
  std::uint64_t rejected_ = 0;
};

}  // namespace linetrack::adapt
