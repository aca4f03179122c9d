#include "table1_runner.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>

#include "trajectory_session.hpp"

namespace linetrack::firmware {
namespace {

double seconds(std::chrono::nanoseconds t) { return static_cast<double>(t.count()) * 1e-9; }

std::string end_text(RunEnd end, const RobotLink& link) {
  const std::string fault = link.fault_text();
  return std::string(to_string(end)) + (fault.empty() ? "" : ": " + fault);
}

}  // namespace

Table1Runner::Table1Runner(const AppConfig& config, RobotLink* link, const std::atomic<bool>* stop)
    : config_(config), link_(link), stop_(stop) {
  if (link_ != nullptr) {
    robot_ = link_->robot();
  }
  if (robot_ != nullptr) {
    // Where the integrator placed the arm (over the line's start): every pass starts there.
    home_ = read_robot_joints(*robot_);
  }
}

std::unique_ptr<SimSession> Table1Runner::session(const control::CalibrationParams& initial,
                                                  bool online) const {
  // Lockstep only on the virtual clock: nothing may wait for the adaptation in real time.
  return std::make_unique<SimSession>(config_, initial, online, /*lockstep=*/robot_ == nullptr,
                                      robot_);
}

std::function<void()> Table1Runner::park_at_once() {
  parked_ = false;
  return [this] { parked_ = link_->park(); };
}

void Table1Runner::require_parked(const std::string& after) const {
  if (!parked_) {
    const std::string fault = link_->fault_text();
    throw TaskError("experiment table1: the robot's session ended after " + after +
                    (fault.empty() ? "" : " (" + fault + ")"));
  }
}

CalibrationResult Table1Runner::calibrate() {
  if (robot_ == nullptr) {
    SimSession s(config_, control::CalibrationParams{}, false);
    return s.calibrate();
  }
  SimSession s(config_, control::CalibrationParams{}, false, /*lockstep=*/false, robot_);
  RealtimeOptions ro;
  ro.executive = config_.executive;
  ro.cycle_source = link_->cycle_source();
  ro.after_loop = park_at_once();
  CalibrationResult r = s.calibrate_realtime(ro, stop_);
  cycles_ += r.cycles;
  violations_ += r.limit_violations;
  require_parked("the test motion");
  return r;
}

void Table1Runner::move_back() {
  const control::JointVector q = read_robot_joints(*robot_);
  const control::JointVector d = home_ - q;
  if (d.cwiseAbs().maxCoeff() < 1e-6) {
    return;
  }
  // Rest to rest on a quintic blend s(x) = 10x^3 - 15x^4 + 6x^5: its peak velocity is
  // 1.875 |d| / T and its peak acceleration 5.774 |d| / T^2; T keeps both within half of every
  // joint's limit, and the limiter behind it stays the safety net.
  const control::JointLimits& lim = config_.cycle.limits;
  double duration = 0.2;
  for (Eigen::Index j = 0; j < d.size(); ++j) {
    const double a = std::abs(d[j]);
    duration = std::max({duration, 1.875 * a / (0.5 * lim.velocity_max[j]),
                         std::sqrt(5.774 * a / (0.5 * lim.acceleration_max[j]))});
  }
  const double period = seconds(config_.cycle.period);
  const auto n = static_cast<std::size_t>(std::ceil(duration / period));
  std::vector<TrajectorySegment> seg(2);
  seg[0].target.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    const double x = static_cast<double>(k + 1) / static_cast<double>(n);
    const double s = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
    seg[0].target[k] = q + s * d;
  }
  seg[1].target.assign(static_cast<std::size_t>(std::ceil(0.25 / period)), home_);  // settle
  std::atomic<std::size_t> done{0};
  const TrajectoryStats st =
      run_trajectory_session(config_, *link_, q, seg, done, stop_, park_at_once());
  cycles_ += st.cycles;
  limited_ += static_cast<std::uint64_t>(st.limited);
  ++moves_back_;
  if (st.end != RunEnd::kCompleted) {
    throw TaskError("experiment table1: the move back to the start pose ended early (" +
                    end_text(st.end, *link_) + "); the arm was brought to rest" +
                    (st.at_rest ? "" : " (not confirmed)"));
  }
  require_parked("the move back to the start pose");
}

RunSummary Table1Runner::pass(SimSession& session, const std::string& csv_file) {
  RunOptions o;
  if (robot_ == nullptr) {
    o.csv_file = csv_file;
    return session.run_pass(o);
  }
  move_back();
  // As many cycles as on the virtual clock (the path and 0.5 s): cycles the controller held
  // pause the plan, and a pass with many may end by its duration before the path's end.
  PassTrace trace;
  if (!csv_file.empty()) {
    trace.points.resize(static_cast<std::size_t>(session.pass_cycles(o) + session.stop_cycles()));
    o.trace = &trace;
  }
  RealtimeOptions ro;
  ro.executive = config_.executive;
  ro.cycle_source = link_->cycle_source();
  ro.after_loop = park_at_once();
  RunSummary s = session.run_realtime(o, ro, stop_);
  ++passes_;
  cycles_ += static_cast<std::int64_t>(s.cycles);
  violations_ += s.sim.position_limit_violations + s.sim.velocity_limit_violations +
                 s.sim.acceleration_limit_violations;
  limited_ += s.setpoints_limited;
  if (s.end != RunEnd::kCompleted && s.end != RunEnd::kDuration) {
    throw TaskError("experiment table1: a pass ended early (" + end_text(s.end, *link_) +
                    "); the arm was brought to rest" + (s.end_at_rest ? "" : " (not confirmed)"));
  }
  if (!s.end_at_rest) {
    // Its stop's deadline came first: the driver holds the controller's setpoint since.
    throw TaskError(
        "experiment table1: a pass ended without the arm at rest (the controlled "
        "stop's deadline); the robot holds where its setpoint was");
  }
  require_parked("a pass along the path");
  if (!csv_file.empty()) {
    std::ofstream csv(csv_file);
    if (!csv) {
      throw TaskError(csv_file + ": cannot write the CSV file");
    }
    csv << "t_s,along_m,path_error_mm,pixel_error_px,measured_pixel_error_px\n"
        << std::setprecision(9);
    for (std::size_t i = 0; i < trace.count; ++i) {
      const TracePoint& p = trace.points[i];
      csv << p.t_s << "," << p.along_m << "," << p.path_error_mm << "," << p.pixel_error_px << ","
          << p.measured_pixel_error_px << "\n";
    }
  }
  return s;
}

void Table1Runner::report(Table1& t) const {
  t.external = robot_ != nullptr;
  t.robot_interface = config_.robot_interface == RobotInterfaceKind::kRsi ? "rsi" : "canopen";
  t.passes_run = passes_;
  t.moves_back = moves_back_;
  t.cycles = cycles_;
  t.limit_violations = violations_;
  t.setpoints_limited = limited_;
}

}  // namespace linetrack::firmware
