#pragma once
/// @file
/// The lower level: the predictive feedforward that makes the manufacturer's joint controller
/// behave like an "ideal robot" (paper sec. 1, refs [1,3]).
///
/// Model, per joint j, identified from the robot's measured response (ref. [3]):
///   u(k) = y(k) + sum_{i=1..F} w_i (y(k+i) - y(k)) + sum_{m=1..P} v_m (y(k-m) - y(k))
/// where u is the commanded and y the measured joint position. The weights are an FIR
/// approximation of the inverse joint dynamics with unit DC gain by construction. At run time
/// y is replaced by the desired joint trajectory q_d, so that the measured joints follow q_d.
///
/// Coupled (cross_taps C > 0): each joint's command also from every other joint l's response,
///   + sum_{l != j} ( sum_{i=1..C} c_{l,i} (y_l(k+i) - y_l(k)) + sum_{m=1..P} d_{l,m} (y_l(k-m) -
///   y_l(k)) ),
/// an FIR approximation of the arm's coupling: one joint's acceleration is a torque on the
/// others' servos (the inertia matrix's off-diagonal terms), which the per-joint model cannot
/// see. Still unit DC gain: a joint standing still is commanded where it is.

#include <Eigen/Core>
#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "linetrack/control/types.hpp"

namespace linetrack::control {

inline constexpr std::size_t kMaxFutureTaps = 64;
inline constexpr std::size_t kMaxPastTaps = 8;
inline constexpr std::size_t kMaxCrossTaps = 16;

struct FeedforwardModel {
  std::chrono::nanoseconds period{0};
  std::size_t future_taps = 0;
  std::size_t past_taps = 0;
  /// future[j][i-1] weighs y(k+i) - y(k) of joint j.
  std::array<std::array<double, kMaxFutureTaps>, kJoints> future{};
  /// past[j][m-1] weighs y(k-m) - y(k) of joint j.
  std::array<std::array<double, kMaxPastTaps>, kJoints> past{};
  /// 0: each joint's command from its own response alone. C > 0: the coupled model (above).
  std::size_t cross_taps = 0;
  /// cross[j][l][i-1] weighs y_l(k+i) - y_l(k) in joint j's command (i = 1..cross_taps),
  /// cross[j][l][kMaxCrossTaps + m - 1] weighs y_l(k-m) - y_l(k) (m = 1..past_taps);
  /// cross[j][j] is unused (zero).
  std::array<std::array<std::array<double, kMaxCrossTaps + kMaxPastTaps>, kJoints>, kJoints>
      cross{};
  /// RMS of the least-squares residual of each joint (rad), a quality figure.
  std::array<double, kJoints> fit_rms_rad{};
  std::size_t samples = 0;
  /// 0: as identified (or loaded); each publication of the adaptive feedforward adds one.
  std::uint64_t version = 0;
};

/// Desired joint positions around step k: at(0) is q_d(k), at(i) is q_d(k+i), at(-m) q_d(k-m).
class DesiredWindow {
 public:
  static constexpr std::ptrdiff_t kPast = static_cast<std::ptrdiff_t>(kMaxPastTaps);
  static constexpr std::ptrdiff_t kFuture = static_cast<std::ptrdiff_t>(kMaxFutureTaps);
  [[nodiscard]] const JointVector& at(std::ptrdiff_t offset) const noexcept {
    return q_[static_cast<std::size_t>(offset + kPast)];
  }
  JointVector& at(std::ptrdiff_t offset) noexcept {
    return q_[static_cast<std::size_t>(offset + kPast)];
  }

 private:
  std::array<JointVector, kMaxPastTaps + kMaxFutureTaps + 1> q_{};
};

/// The weights of one joint's command: F + P, and with cross_taps C > 0 another 5 (C + P).
[[nodiscard]] constexpr std::size_t feedforward_joint_weights(std::size_t future_taps,
                                                              std::size_t past_taps,
                                                              std::size_t cross_taps) noexcept {
  return future_taps + past_taps + (cross_taps > 0 ? (kJoints - 1) * (cross_taps + past_taps) : 0);
}

/// Joint @p joint's weights as one vector, in the regressor's order: its own future taps, its
/// own past taps, then for every other joint l in ascending order its C future and P past taps.
Eigen::VectorXd joint_weights(const FeedforwardModel& model, std::size_t joint);
/// Sets joint @p joint's weights from @p w (joint_weights' order and size).
void set_joint_weights(FeedforwardModel& model, std::size_t joint, const Eigen::VectorXd& w);
/// Joint @p joint's cross weights alone, joint_weights' tail: for every other joint l in
/// ascending order its C future and P past taps, 5 (C + P) values (none without cross taps).
/// The one layout of the model file's `cross` and the recording's /loop/feedforward_cross.
std::vector<double> cross_weights(const FeedforwardModel& model, std::size_t joint);
/// Sets joint @p joint's cross weights from @p w (cross_weights' order and size; another size
/// throws std::invalid_argument).
void set_cross_weights(FeedforwardModel& model, std::size_t joint, std::span<const double> w);

/// One joint's least-squares problem over a run, as its normal equations: the regressor rows
/// a(k) = (y(k+i) - y(k) for i = 1..F, y(k-m) - y(k) for m = 1..P; with cross taps the other
/// joints' in joint_weights' order) and the targets
/// b(k) = u(k) - y(k), summed as A^T A, A^T b and b^T b over the usable rows. Sums add, so
/// windows of a stream can be judged and refitted without keeping their rows.
/// Not RT (Eigen's dynamic sizes allocate): identification and the adaptation thread.
struct FeedforwardNormal {
  Eigen::MatrixXd ata;
  Eigen::VectorXd atb;
  double btb = 0.0;
  std::size_t rows = 0;
};

/// The normal equations of every joint over a run (the same rows as identify_feedforward).
/// @p usable as there. Rows whose window reaches outside the run are left out.
std::array<FeedforwardNormal, kJoints> feedforward_normal_equations(
    std::span<const JointVector> commanded, std::span<const JointVector> measured,
    std::size_t future_taps, std::size_t past_taps, std::size_t cross_taps,
    std::span<const std::uint8_t> usable = {});

/// RMS residual (rad) of @p model's joint @p joint on @p normal: how well it predicts the
/// commands from the measured response there (0 rows: NaN).
double feedforward_residual_rms(const FeedforwardModel& model, std::size_t joint,
                                const FeedforwardNormal& normal) noexcept;

/// The weights of joint @p joint refitted on @p normal with a pull toward @p prior's:
///   w = argmin |A w - b|^2 + lambda s |w - w_prior|^2,  s = trace(A^T A) / taps
/// (lambda = @p prior_weight; with a zero prior this is identify_feedforward's ridge). The
/// directions the data excite move to the data, the others stay at the prior. Returns the
/// model with only that joint's weights and fit_rms_rad changed.
FeedforwardModel refine_feedforward_joint(const FeedforwardModel& prior, std::size_t joint,
                                          const FeedforwardNormal& normal, double prior_weight);

/// The commanded joint positions for step k. RT-safe.
JointVector apply_feedforward_rt(const FeedforwardModel& model,
                                 const DesiredWindow& desired) noexcept;

/// Least-squares identification from one excitation run (setup time, allocates).
/// @p commanded and @p measured hold one joint vector per period, aligned by step.
/// @p cross_taps 0: per joint; > 0: the coupled model (at most future_taps and kMaxCrossTaps).
/// @p usable (empty: all): per step, 0 where the pair is not evidence of the plant (no joint
/// sample, a robot that held or moved on without the command); every regression row whose
/// window holds such a step is left out.
/// Throws std::invalid_argument when the data are too short for the requested taps.
FeedforwardModel identify_feedforward(std::span<const JointVector> commanded,
                                      std::span<const JointVector> measured,
                                      std::chrono::nanoseconds period, std::size_t future_taps,
                                      std::size_t past_taps, std::size_t cross_taps, double ridge,
                                      std::span<const std::uint8_t> usable = {});

}  // namespace linetrack::control
