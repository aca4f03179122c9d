#include "linetrack/adapt/time_scale_estimator.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <sstream>

namespace linetrack::adapt {
namespace {

std::chrono::nanoseconds ns(double s) {
  return std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(s * 1e9)));
}

}  // namespace

TimeScaleEstimate estimate_time_scale(const std::vector<MiddleRowSample>& samples,
                                      const control::PoseHistory& joints,
                                      const control::CameraModule& camera,
                                      const control::Vec3& direction,
                                      std::chrono::nanoseconds period,
                                      const control::CalibrationParams& initial,
                                      const TimeScaleConfig& config) {
  TimeScaleEstimate est;
  control::CalibrationParams p = initial;
  const double t_step = static_cast<double>(period.count()) * 1e-9;
  const control::Vec3 n_world = direction.normalized();
  const control::Vec3 n = camera.work_frame().linear().transpose() * n_world;  // work frame
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (std::size_t it = 0; it < std::max<std::size_t>(1, config.iterations); ++it) {
    std::vector<Eigen::Vector3d> rows;
    std::vector<double> rhs;
    for (const MiddleRowSample& s : samples) {
      control::Pose cam;
      control::Pose before;
      control::Pose after;
      const auto exposure = s.trigger_stamp + ns(p.time_offset_s);
      control::CalibrationParams at = p;
      at.time_offset_s = 0.0;  // poses below are taken at explicit instants
      if (!camera.camera_pose_at_rt(joints, exposure, at, cam) ||
          !camera.camera_pose_at_rt(joints, exposure - period, at, before) ||
          !camera.camera_pose_at_rt(joints, exposure + period, at, after)) {
        continue;
      }
      control::Vec3 point;
      if (!camera.line_point_rt(cam, s.xi, s.eta, p, point)) {
        continue;
      }
      const control::Pose to_work = camera.work_frame().inverse();
      const control::Vec3 c = to_work * cam.translation();
      // eq. 5 along the motion direction: x_s = x_c + z xi (1 + dm) + dk * (x_c(k+1) - x_c(k))
      // with the step displacement taken centrally, so either sign of dk is linearised alike.
      const double x = n.dot(point);
      const double v = 0.5 * n.dot(to_work * after.translation() - to_work * before.translation());
      const double r = n.dot(point - c);  // the true offset is (1 + delta m) times this
      rows.emplace_back(1.0, -v, -r);
      rhs.push_back(x);
    }
    est.frames = rows.size();
    if (rows.size() < std::max<std::size_t>(config.min_frames, 4)) {
      est.reason =
          "only " + std::to_string(rows.size()) + " frames with the line in the middle row";
      return est;
    }
    Eigen::MatrixXd a(static_cast<Eigen::Index>(rows.size()), 3);
    Eigen::VectorXd b(static_cast<Eigen::Index>(rows.size()));
    for (std::size_t i = 0; i < rows.size(); ++i) {
      a.row(static_cast<Eigen::Index>(i)) = rows[i].transpose();
      b[static_cast<Eigen::Index>(i)] = rhs[i];
    }
    const Eigen::Matrix3d ata = a.transpose() * a;
    const Eigen::Vector3d sol = ata.ldlt().solve(a.transpose() * b);
    // sol = [x_s, delta k, delta m]: remaining errors w.r.t. the current parameters.
    const Eigen::VectorXd res = a * sol - b;
    const double dof = static_cast<double>(rows.size()) - 3.0;
    const double sigma2 = res.squaredNorm() / dof;
    cov = sigma2 * ata.inverse();
    est.residual_rms_m = std::sqrt(res.squaredNorm() / static_cast<double>(rows.size()));
    const Eigen::Vector3d scale = ata.diagonal().cwiseSqrt().cwiseInverse();
    const Eigen::Matrix3d normalised = scale.asDiagonal() * ata * scale.asDiagonal();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(normalised);
    est.condition = eig.eigenvalues().maxCoeff() / std::max(1e-300, eig.eigenvalues().minCoeff());
    p.time_offset_s += sol[1] * t_step;
    p.scale_error = (1.0 + p.scale_error) * (1.0 + sol[2]) - 1.0;
  }
  est.time_offset_s = p.time_offset_s;
  est.dk_steps = p.time_offset_s / t_step;
  est.scale_error = p.scale_error;
  est.se_time_offset_s = std::sqrt(cov(1, 1)) * t_step;
  est.se_scale_error = std::sqrt(cov(2, 2));
  std::ostringstream why;
  if (est.se_time_offset_s > config.max_se_time_offset_s) {
    why << "standard error of the time offset " << est.se_time_offset_s << " s > "
        << config.max_se_time_offset_s << " s; ";
  }
  if (est.se_scale_error > config.max_se_scale_error) {
    why << "standard error of the scale " << est.se_scale_error << " > "
        << config.max_se_scale_error << "; ";
  }
  if (est.condition > config.max_condition) {
    why << "condition number " << est.condition << " > " << config.max_condition
        << " (dk and dm not separable); ";
  }
  est.reason = why.str();
  est.accepted = est.reason.empty();
  if (!est.accepted) {
    est.reason += "more excitation needed (amplitude or speed of the test motion)";
  }
  return est;
}

}  // namespace linetrack::adapt
