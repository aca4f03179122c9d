#pragma once
/// @file
/// The camera module of the paper: camera pose at the (corrected) exposure instant and the
/// mapping between normalised image coordinates and points on the work plane, with the
/// calibration corrections dk (time), dalpha (rotation about the optical axis) and dm (scale).

#include <chrono>

#include "linetrack/control/calibration.hpp"
#include "linetrack/control/kinematics.hpp"
#include "linetrack/control/pose_history.hpp"
#include "linetrack/control/types.hpp"

namespace linetrack::control {

/// Nominal mounting of camera and tool on the flange (the hand-eye transform aT_c).
struct CameraMount {
  Pose flange_to_camera = Pose::Identity();
  Pose flange_to_tcp = Pose::Identity();
};

class CameraModule {
 public:
  CameraModule(const ArmKinematics& kinematics, const CameraMount& mount, const Pose& work_frame);

  /// Nominal camera pose in the base frame for joints @p q. RT-safe.
  [[nodiscard]] Pose camera_pose_rt(const JointVector& q) const noexcept;

  /// Camera pose at trigger_stamp + params.time_offset_s, from the joint history (paper eq. 10,
  /// interpolated in joint space, so offsets beyond one step work). RT-safe.
  bool camera_pose_at_rt(const PoseHistory& history, std::chrono::nanoseconds trigger_stamp,
                         const CalibrationParams& params, Pose& camera) const noexcept;

  /// Normalised image coordinates (xi, eta) at which the work-plane point @p world appears,
  /// with the rotation correction applied (eq. 8 inverted). RT-safe.
  bool project_rt(const Pose& camera, const Vec3& world, const CalibrationParams& params,
                  double& xi, double& eta) const noexcept;

  /// The work-frame point seen at (xi, eta): rotation (eq. 11) then the ray meets the nominal
  /// work plane (eqs. 3, 8) at a depth scaled by (1 + dm). RT-safe.
  bool line_point_rt(const Pose& camera, double xi, double eta, const CalibrationParams& params,
                     Vec3& work_point) const noexcept;

  [[nodiscard]] const CameraMount& mount() const noexcept { return mount_; }
  [[nodiscard]] const Pose& work_frame() const noexcept { return work_frame_; }

 private:
  const ArmKinematics& kinematics_;
  CameraMount mount_;
  Pose work_frame_;
  Pose base_to_work_;
};

}  // namespace linetrack::control
