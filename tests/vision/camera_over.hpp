#pragma once
// The vision tests' camera: looking straight down on the work plane from @p height, its image
// x along the plane's y and its rows along the plane's x (the cell's mount), turned by @p yaw.

#include <Eigen/Geometry>

#include "linetrack/control/types.hpp"

namespace linetrack::vision {

inline control::Pose camera_over(double x, double y, double height, double yaw = 0.0) {
  control::Pose p = control::Pose::Identity();
  control::Mat3 r;
  r.col(0) = control::Vec3(0, 1, 0);
  r.col(1) = control::Vec3(1, 0, 0);
  r.col(2) = control::Vec3(0, 0, -1);
  p.linear() = Eigen::AngleAxisd(yaw, control::Vec3::UnitZ()).toRotationMatrix() * r;
  p.translation() = control::Vec3(x, y, height);
  return p;
}

}  // namespace linetrack::vision
