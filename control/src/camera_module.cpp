#include "linetrack/control/camera_module.hpp"

#include <cmath>

namespace linetrack::control {

CameraModule::CameraModule(const ArmKinematics& kinematics, const CameraMount& mount,
                           const Pose& work_frame)
    : kinematics_(kinematics),
      mount_(mount),
      work_frame_(work_frame),
      base_to_work_(work_frame.inverse()) {}

Pose CameraModule::camera_pose_rt(const JointVector& q) const noexcept {
  return kinematics_.forward_rt(q) * mount_.flange_to_camera;
}

bool CameraModule::camera_pose_at_rt(const PoseHistory& history,
                                     std::chrono::nanoseconds trigger_stamp,
                                     const CalibrationParams& params, Pose& camera) const noexcept {
  const auto offset =
      std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(params.time_offset_s * 1e9)));
  JointVector q;
  if (!history.interpolate_rt(trigger_stamp + offset, q)) {
    return false;
  }
  camera = camera_pose_rt(q);
  return true;
}

bool CameraModule::project_rt(const Pose& camera, const Vec3& world,
                              const CalibrationParams& params, double& xi,
                              double& eta) const noexcept {
  const Vec3 p_nominal = camera.inverse() * world;
  // Measured coordinates live in the true camera frame = nominal rotated by dalpha.
  const double c = std::cos(params.optical_axis_rotation_rad);
  const double s = std::sin(params.optical_axis_rotation_rad);
  const double x = c * p_nominal.x() + s * p_nominal.y();
  const double y = -s * p_nominal.x() + c * p_nominal.y();
  if (p_nominal.z() <= 1e-6) {
    return false;
  }
  xi = x / p_nominal.z();
  eta = y / p_nominal.z();  // eq. 8: y = eta * z
  return true;
}

bool CameraModule::line_point_rt(const Pose& camera, double xi, double eta,
                                 const CalibrationParams& params, Vec3& work_point) const noexcept {
  const double c = std::cos(params.optical_axis_rotation_rad);
  const double s = std::sin(params.optical_axis_rotation_rad);
  // eq. 11: R_alpha applied to the measurement (first order: xi - dalpha*eta, eta + dalpha*xi).
  const Vec3 ray_camera(c * xi - s * eta, s * xi + c * eta, 1.0);
  const Pose camera_in_work = base_to_work_ * camera;
  const Vec3 ray = camera_in_work.linear() * ray_camera;
  const Vec3& origin = camera_in_work.translation();
  if (ray.z() >= -1e-9) {
    return false;  // the ray does not reach the work plane
  }
  const double depth = -origin.z() / ray.z();  // eq. 3: x = xi * z on the nominal plane
  work_point = origin + (1.0 + params.scale_error) * depth * ray;
  return true;
}

}  // namespace linetrack::control
