#pragma once
/// @file
/// Plain value types shared by the control module: joint vectors, poses, joint limits.

#include <Eigen/Geometry>
#include <array>
#include <cstddef>

namespace linetrack::control {

/// Number of joints of the arm (6-axis industrial arm with a spherical wrist).
inline constexpr std::size_t kJoints = 6;

using JointVector = Eigen::Matrix<double, kJoints, 1>;
using Pose = Eigen::Isometry3d;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

/// Joint limits in joint space (rad, rad/s, rad/s^2).
struct JointLimits {
  JointVector position_min = JointVector::Constant(-3.14);
  JointVector position_max = JointVector::Constant(3.14);
  JointVector velocity_max = JointVector::Constant(2.0);
  JointVector acceleration_max = JointVector::Constant(10.0);
};

}  // namespace linetrack::control
