#pragma once
/// @file
/// Forward and analytic inverse kinematics of a 6R arm with a spherical wrist
/// (KUKA KR-6 / PUMA structure) in standard Denavit-Hartenberg convention.

#include <array>
#include <string>

#include "linetrack/control/types.hpp"

namespace linetrack::control {

/// Standard DH table: T_i = Rz(theta_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
struct DhParameters {
  std::array<double, kJoints> a{};
  std::array<double, kJoints> d{};
  std::array<double, kJoints> alpha{};
  std::array<double, kJoints> theta_offset{};
};

/// The DH pattern the analytic inverse supports. d2, d3, d5, a4, a5, a6 must be zero.
inline constexpr std::array<double, kJoints> kSphericalWristAlpha = {
    -1.5707963267948966, 0.0, -1.5707963267948966, 1.5707963267948966, -1.5707963267948966, 0.0};

/// Result of an inverse-kinematics request (RT hot path: an enum, not an exception).
enum class IkResult { kOk, kUnreachable, kOutsideLimits };

/// Maximum number of distinct analytic solutions (shoulder x elbow x wrist).
inline constexpr std::size_t kMaxIkSolutions = 8;

class ArmKinematics {
 public:
  explicit ArmKinematics(const DhParameters& dh);

  /// Returns an empty string when @p dh has the spherical-wrist structure, else the reason.
  static std::string check_structure(const DhParameters& dh);

  /// Flange pose in the base frame. RT-safe.
  [[nodiscard]] Pose forward_rt(const JointVector& q) const noexcept;

  /// All analytic solutions for a flange pose; returns how many were written. RT-safe.
  std::size_t inverse_all_rt(const Pose& flange,
                             std::array<JointVector, kMaxIkSolutions>& out) const noexcept;

  /// The solution nearest @p seed (each joint wrapped by 2*pi to lie nearest the seed) that
  /// lies within @p limits. RT-safe.
  IkResult inverse_nearest_rt(const Pose& flange, const JointVector& seed,
                              const JointLimits& limits, JointVector& out) const noexcept;

  [[nodiscard]] const DhParameters& dh() const noexcept { return dh_; }

 private:
  DhParameters dh_;
};

}  // namespace linetrack::control
