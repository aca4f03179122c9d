// Relations between configuration keys, checked after every key was read on its own.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "app_schema.hpp"
#include "linetrack/control/feedforward.hpp"
#include "linetrack/control/kinematics.hpp"

namespace linetrack::firmware {

namespace {

/// The lens model is one-to-one over the image: on a 65 x 65 grid of pixels (corners included)
/// each undistorts, distorts back to itself, and the ideal points keep the pixels' order along
/// rows and columns (a fold would put two rays on one pixel: no lens does that).
bool lens_inverts(const vision::Intrinsics& in) {
  if (in.distortion.none()) {
    return true;
  }
  constexpr int kGrid = 64;
  constexpr std::size_t kSide = 65;  // kGrid + 1 points a side
  std::vector<double> xi(kSide * kSide);
  std::vector<double> eta(xi.size());
  for (int b = 0; b <= kGrid; ++b) {
    for (int a = 0; a <= kGrid; ++a) {
      const double u = -0.5 + in.width_px * a / static_cast<double>(kGrid);
      const double v = -0.5 + in.height_px * b / static_cast<double>(kGrid);
      const std::size_t k = static_cast<std::size_t>(b) * kSide + static_cast<std::size_t>(a);
      double u2 = 0.0;
      double v2 = 0.0;
      if (!in.normalised_of(u, v, xi[k], eta[k])) {
        return false;
      }
      in.pixel_of(xi[k], eta[k], u2, v2);
      if (std::abs(u2 - u) > 1e-6 || std::abs(v2 - v) > 1e-6 || (a > 0 && xi[k] <= xi[k - 1]) ||
          (b > 0 && eta[k] <= eta[k - kSide])) {
        return false;
      }
    }
  }
  return true;
}

}  // namespace

void check_consistency(ConfigReader& r, AppConfig& c) {
  const std::string structure = control::ArmKinematics::check_structure(c.cycle.dh);
  if (!structure.empty()) {
    r.inconsistent("robot.dh", structure);
  }
  for (Eigen::Index j = 0; j < 6; ++j) {
    if (c.cycle.limits.position_min[j] >= c.cycle.limits.position_max[j]) {
      r.inconsistent("robot.limits.position_max_rad[" + std::to_string(j) + "]",
                     "must be greater than position_min_rad[" + std::to_string(j) + "]");
    }
    if (c.home_joints[j] < c.cycle.limits.position_min[j] ||
        c.home_joints[j] > c.cycle.limits.position_max[j]) {
      r.inconsistent("robot.home_joints_rad[" + std::to_string(j) + "]",
                     "outside the joint position limits");
    }
  }
  const auto& in = c.cycle.intrinsics;
  if (in.cx_px < 0 || in.cx_px > in.width_px - 1 || in.cy_px < 0 || in.cy_px > in.height_px - 1) {
    r.inconsistent("camera.principal_point_px", "must lie inside the image");
  }
  if (!lens_inverts(in)) {
    r.inconsistent("camera.distortion",
                   "the lens model does not invert over the whole image (it folds): not a real "
                   "lens' k1 k2 p1 p2");
  }
  if (!lens_inverts(c.sim.intrinsics)) {
    r.inconsistent("sim.camera.distortion_error",
                   "camera.distortion plus this error does not invert over the whole image (the "
                   "simulated lens folds)");
  }
  if (c.cycle.extractor.min_width_px >= c.cycle.extractor.max_width_px) {
    r.inconsistent("vision.min_width_px", "must be less than vision.max_width_px");
  }
  if (c.sim.render.line_grey >= c.sim.render.background) {
    r.inconsistent("sim.camera.line_grey",
                   "the cable must be darker than sim.camera.background_grey");
  }
  const auto& ref = c.cycle.reference;
  if (ref.end_m <= ref.start_m) {
    r.inconsistent("cell.reference.end_m", "must be greater than cell.reference.start_m");
  }
  const double period_s = static_cast<double>(c.cycle.period.count()) * 1e-9;
  if (c.identify.max_frequency_hz >= 0.5 / period_s) {
    r.inconsistent("identify.max_frequency_hz",
                   "must be below the Nyquist frequency 1/(2 loop.period_s)");
  }
  if (c.identify.min_frequency_hz >= c.identify.max_frequency_hz) {
    r.inconsistent("identify.min_frequency_hz", "must be below identify.max_frequency_hz");
  }
  const auto& ff = c.adapt.feedforward;
  if (ff.enabled) {
    if (!c.cycle.feedforward_enabled) {
      r.inconsistent("adapt.feedforward.enabled",
                     "needs control.feedforward: true (a model to adapt)");
    }
    if (ff.window_s < ff.update_every_s) {
      r.inconsistent("adapt.feedforward.window_s",
                     "must hold at least adapt.feedforward.update_every_s");
    }
    // Each part of the window (fit, hold-out, the newest update for the probation) must
    // overdetermine a joint's weights ten times: the same rule as the identification's.
    const double taps = static_cast<double>(c.identify.future_taps + c.identify.past_taps);
    const double weights = static_cast<double>(control::feedforward_joint_weights(
        c.identify.future_taps, c.identify.past_taps, c.identify.cross_taps));
    const double shortest =
        std::min({ff.window_s * ff.holdout_fraction, ff.window_s * (1.0 - ff.holdout_fraction),
                  ff.update_every_s});
    const double part_min = 10.0 * (weights + 1.0) + taps;  // rows: the part minus the taps
    if (shortest / period_s < part_min) {
      r.inconsistent(
          "adapt.feedforward.window_s",
          "too short for the model's weights (identify.future_taps + past_taps, with "
          "identify.cross_taps 5 (cross + past) more): each of the "
          "hold-out, the fitted part and adapt.feedforward.update_every_s needs at least " +
              std::to_string(static_cast<int>(part_min)) + " loop periods");
    }
  }
  if (c.trigger.gpiod.pulse_width >= c.cycle.period) {
    r.inconsistent("trigger.pulse_width_s", "must be shorter than loop.period_s");
  }
  if (c.trigger.gpiod.offset >= c.cycle.period) {
    r.inconsistent("trigger.offset_s", "must be shorter than loop.period_s");
  }
  if (c.trigger.gpiod.strobe_window >= c.cycle.period) {
    r.inconsistent("trigger.strobe_window_s", "must be shorter than loop.period_s");
  }
  if (c.trigger.sim.strobe_delay + c.trigger.sim.strobe_jitter >= c.trigger.gpiod.strobe_window) {
    r.inconsistent("trigger.sim.strobe_delay_s",
                   "plus the jitter must lie inside "
                   "trigger.strobe_window_s");
  }
  c.camera.aravis.trigger_offset = c.trigger.gpiod.offset;
  c.camera.gige.trigger_offset = c.trigger.gpiod.offset;
  c.camera.v4l2.trigger_offset = c.trigger.gpiod.offset;
  c.camera.v4l2_output.trigger_offset = c.trigger.gpiod.offset;
  c.camera.v4l2.max_stamp_error = c.camera.aravis.max_stamp_error;
  c.camera.v4l2.stamp_delay = c.camera.aravis.stamp_delay;
  // A triggered V4L2 camera's frames are tied by the loop's pulses (PulseTiedCamera).
  c.camera.v4l2.tie_to_grid = !c.camera.triggered;
  if (c.camera.serve_v4l2 && c.camera.kind != CameraKind::kV4l2) {
    r.inconsistent("sim.v4l2.serve", "writes into a V4L2 output: needs camera.driver: v4l2");
  }
  if (c.camera.serve_gige && c.camera.kind != CameraKind::kAravis) {
    r.inconsistent("sim.gige.serve", "serves a GigE Vision camera: needs camera.driver: aravis");
  }
  if ((c.camera.serve_gige || c.camera.serve_v4l2) && c.sim.intrinsics.line_time_s != 0.0) {
    r.inconsistent(c.camera.serve_gige ? "sim.gige.serve" : "sim.v4l2.serve",
                   "the served cameras render each frame at one pose (a global shutter): a "
                   "rolling shutter (camera.line_time_s, sim.camera.line_time_error_s) is the "
                   "simulated cell's own camera's");
  }
  if (c.camera.kind == CameraKind::kAravis && c.camera.aravis.trigger == "Software" &&
      c.trigger.kind == TriggerKind::kGpiod) {
    r.inconsistent("camera.aravis.trigger",
                   "is Software while trigger.driver is gpiod: use the camera's trigger line "
                   "(e.g. Line1) wired to trigger.output_line");
  }
  if (!c.camera.gige.gpio_sim_dir.empty() && c.camera.aravis.trigger != "Line1") {
    r.inconsistent("sim.gige.gpio_sim_dir",
                   "wires the served camera's trigger input Line1: needs camera.aravis.trigger: "
                   "Line1");
  }
  if (c.robot_interface == RobotInterfaceKind::kCanopen) {
    c.canopen.master.period = c.cycle.period;
    std::set<int> ids(c.canopen.master.node_ids.begin(), c.canopen.master.node_ids.end());
    if (ids.size() != 6) {
      r.inconsistent("robot.canopen.node_ids", "the six node ids must differ");
    }
    if (c.canopen.master.sync_window_fraction <= c.canopen.master.tpdo_deadline_fraction) {
      r.inconsistent("robot.canopen.sync_window_fraction",
                     "must exceed robot.canopen.tpdo_deadline_fraction (the setpoint goes out "
                     "after the reports and the cycle's computation, inside the window)");
    }
    if (c.canopen.master.sync_window_fraction * static_cast<double>(c.cycle.period.count()) +
            static_cast<double>(drivers::canopen::kSyncWireMargin.count()) >=
        static_cast<double>(c.cycle.period.count())) {
      r.inconsistent("robot.canopen.sync_window_fraction",
                     "leaves less than 0.2 ms of loop.period_s before the next SYNC (a late report "
                     "could not be told from the next one)");
    }
    if (c.canopen.master.heartbeat_timeout_ms <= c.canopen.master.heartbeat_ms) {
      r.inconsistent("robot.canopen.heartbeat_timeout_ms",
                     "must exceed robot.canopen.heartbeat_ms");
    }
    for (std::size_t j = 0; j < 6; ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      // The drives' ramps (quick stop, fault, a lost setpoint) must be a motion the joint can
      // make: above its acceleration limit the ramp itself would be the violation.
      if (c.canopen.master.quick_stop_decel_rad_s2 > c.cycle.limits.acceleration_max[i]) {
        r.inconsistent("robot.canopen.quick_stop_decel_rad_s2",
                       "exceeds joint " + std::to_string(j + 1) +
                           "'s acceleration limit robot.limits.acceleration_rad_s2[" +
                           std::to_string(j) + "]");
      }
      // The defence in depth checks against the robot's own limits.
      c.canopen.master.position_min[j] = c.cycle.limits.position_min[i];
      c.canopen.master.position_max[j] = c.cycle.limits.position_max[i];
      c.canopen.master.velocity_max[j] = c.cycle.limits.velocity_max[i];
    }
  }
  {
    // The arm's model file, relative to the configuration's directory.
    const std::filesystem::path f(c.sim.mujoco.model_file);
    c.sim.mujoco.model_file =
        f.is_absolute() ? f.string() : (std::filesystem::path(c.file).parent_path() / f).string();
    if (c.sim.arm_model == drivers::sim::ArmModel::kMujoco &&
        !std::filesystem::is_regular_file(c.sim.mujoco.model_file)) {
      r.inconsistent("sim.robot.mujoco.model_file",
                     "'" + c.sim.mujoco.model_file + "' is not a file");
    }
  }
  if (c.robot_interface == RobotInterfaceKind::kRsi) {
    c.rsi.robot.period = c.cycle.period;
    if (c.cycle.period.count() % 1'000'000 != 0) {
      r.inconsistent("loop.period_s",
                     "robot.interface: rsi needs a whole number of milliseconds "
                     "(the robot's IPOC counts them; 0.004 for #IPO_FAST)");
    }
    for (const double s : c.rsi.robot.axis_sign) {
      if (s != 1.0 && s != -1.0) {
        r.inconsistent("robot.rsi.axis_sign", "each must be 1 or -1");
      }
    }
    const std::filesystem::path f(c.rsi.config_file);
    c.rsi.config_file =
        f.is_absolute() ? f.string() : (std::filesystem::path(c.file).parent_path() / f).string();
    try {
      c.rsi.robot.ethernet = drivers::rsi::load_ethernet_config(c.rsi.config_file);
    } catch (const drivers::rsi::EthernetConfigError& e) {
      r.inconsistent("robot.rsi.config_file", e.what());
    }
  }
  if (c.adapt.adaptation.rotation.min_equations > c.adapt.adaptation.rotation.window) {
    r.inconsistent("adapt.rotation.min_equations",
                   "must not exceed the equations of adapt.rotation.window_s (" +
                       std::to_string(c.adapt.adaptation.rotation.window) + ")");
  }
  const double samples = c.identify.duration_s / period_s;
  if (samples > 200000.0) {
    r.inconsistent("identify.duration_s",
                   "more than 200000 loop periods (the least squares would need gigabytes)");
  }
  // The simulated cell keeps the joint states of the last (latency + 4) periods.
  // With a rolling shutter the first row is exposed cy line times before the frame's stamp,
  // the last one (height - 1 - cy) after it.
  const vision::Intrinsics& true_in = c.sim.intrinsics;
  const double first_row_s = std::chrono::duration<double>(true_in.row_time_offset(0.0)).count();
  const double last_row_s =
      std::chrono::duration<double>(true_in.row_time_offset(true_in.height_px - 1.0)).count();
  if (true_in.line_time_s < 0.0) {
    r.inconsistent("sim.camera.line_time_error_s",
                   "camera.line_time_s plus this error must be at least 0 (the simulated camera "
                   "exposes its rows top to bottom)");
  }
  if (c.sim.truth.time_offset_s - 0.5 * c.sim.exposure_s + first_row_s < -3.0 * period_s) {
    r.inconsistent("sim.truth.time_offset_s",
                   "the exposure (of the first row, with camera.line_time_s) may start at most 3 "
                   "loop periods before its trigger");
  }
  // The frame of step k arrives latency steps later: the exposure must be over by then.
  const double exposure_end = c.sim.truth.time_offset_s + 0.5 * c.sim.exposure_s + last_row_s;
  if (exposure_end > static_cast<double>(c.sim.latency_steps) * period_s) {
    r.inconsistent(true_in.line_time_s > 0.0 ? "camera.line_time_s" : "sim.truth.time_offset_s",
                   "the exposure (of the last row, with camera.line_time_s) would end after its "
                   "frame is delivered (camera.latency_steps x loop.period_s)");
  }
  const std::size_t every = c.cycle.upper.stride;
  if (c.cycle.upper.lookahead_steps * every > control::kMaxLookahead) {
    r.inconsistent("vision.lookahead_steps",
                   "times camera.every_cycles must be at most " +
                       std::to_string(control::kMaxLookahead) +
                       " loop cycles (the frames the rotation's estimation pairs are kept that "
                       "long)");
  }
  if (c.camera.triggered) {
    if (c.camera.kind == CameraKind::kAravis) {
      if (c.trigger.kind != TriggerKind::kGpiod) {
        r.inconsistent("camera.triggered",
                       "with camera.driver aravis needs trigger.driver gpiod: the camera is "
                       "triggered on a wire (camera.aravis.trigger: its line)");
      } else if (c.camera.aravis.trigger == "Off") {
        r.inconsistent("camera.aravis.trigger",
                       "is Off (free run) while camera.triggered: use the camera's trigger line "
                       "(e.g. Line1) wired to trigger.output_line");
      }
      if (c.camera.serve_gige && c.camera.gige.gpio_sim_dir.empty()) {
        r.inconsistent("camera.triggered",
                       "with sim.gige.serve needs sim.gige.gpio_sim_dir: the served camera must "
                       "see the trigger line the loop drives");
      }
    }
    if (c.camera.kind == CameraKind::kV4l2 && c.trigger.kind != TriggerKind::kGpiod) {
      r.inconsistent("camera.triggered",
                     "with camera.driver v4l2 needs trigger.driver gpiod: a V4L2 camera is "
                     "triggered on a wire");
    }
    if (c.camera.kind == CameraKind::kV4l2 && c.camera.serve_v4l2 &&
        c.camera.v4l2_output.gpio_sim_dir.empty()) {
      r.inconsistent("camera.triggered",
                     "with sim.v4l2.serve needs sim.v4l2.gpio_sim_dir: the served camera must "
                     "see the trigger line the loop drives");
    }
    // The pulse's event is complete once its strobe window closed (and, on GPIO, the edge's
    // delivery bound passed): before the frame is due, or every frame would wait for it.
    const bool gpiod = c.trigger.kind == TriggerKind::kGpiod;
    const std::chrono::nanoseconds complete =
        gpiod ? c.trigger.gpiod.strobe_window + c.trigger.gpiod.edge_delivery
              : c.trigger.sim.strobe_window;
    if (complete > static_cast<std::int64_t>(c.sim.latency_steps) * c.cycle.period) {
      r.inconsistent("trigger.strobe_window_s",
                     gpiod ? "plus trigger.edge_delivery_s must be at most camera.latency_steps "
                             "x loop.period_s (a pulse's event must be complete before its frame "
                             "is due)"
                           : "must be at most camera.latency_steps x loop.period_s (a pulse's "
                             "event must be complete before its frame is due)");
    }
    // The frame's step is its exposure stamp rounded to the loop's grid.
    const std::chrono::nanoseconds late =
        c.trigger.gpiod.offset +
        std::max(c.trigger.gpiod.exposure_delay,
                 gpiod ? std::chrono::nanoseconds(0)
                       : c.trigger.sim.strobe_delay + c.trigger.sim.strobe_jitter);
    if (2 * late >= c.cycle.period) {
      r.inconsistent("trigger.offset_s",
                     "plus the strobe's delay (or trigger.exposure_delay_s) must stay below half "
                     "of loop.period_s (a frame's step is its exposure stamp on the loop's grid)");
    }
  }
  if (every > 1 && c.camera.kind != CameraKind::kSim && !c.camera.triggered) {
    r.inconsistent("camera.every_cycles",
                   "above 1 with camera.driver aravis or v4l2 needs camera.triggered (the loop's "
                   "pulses every n-th cycle): untriggered, the GigE software trigger and the V4L2 "
                   "grid tie run every cycle");
  }
  // Line: strictly increasing x, covering the path plus what the camera sees ahead at the end.
  const auto& pts = c.sim.line_points;
  for (std::size_t i = 1; i < pts.size(); ++i) {
    if (pts[i][0] <= pts[i - 1][0]) {
      r.inconsistent("sim.line.points[" + std::to_string(i) + "]",
                     "x must increase strictly along the line");
    }
  }
  // The fastest the steps go: the set speed, with time scaling at most the rows' grid speed.
  const double fastest = c.cycle.upper.grid_speed_mps > 0.0
                             ? std::min(ref.speed_mps, c.cycle.upper.grid_speed_mps)
                             : ref.speed_mps;
  const double ahead =
      static_cast<double>(c.cycle.upper.lookahead_steps * every) * fastest * period_s;
  if (pts.front()[0] > ref.start_m - 0.02 || pts.back()[0] < ref.end_m + ahead + 0.02) {
    std::ostringstream os;
    os << "the line must cover the reference path [" << ref.start_m << ", " << ref.end_m
       << "] plus the look-ahead distance " << ahead << " m (and 0.02 m margin)";
    r.inconsistent("sim.line.points", os.str());
  }
  // Rows for the look-ahead must be inside the image (eq. 8 at the nominal camera height).
  const control::JointVector q0 = start_joints(c);
  const control::ArmKinematics kin(c.cycle.dh);
  const control::Vec3 cam = c.cycle.reference.work_frame.inverse() *
                            (kin.forward_rt(q0) * c.cycle.mount.flange_to_camera).translation();
  if (cam.z() <= 0.0) {
    r.inconsistent("cell.reference.tcp_height_m", "the camera would be below the work plane");
  }
  // The test motion must keep the line inside the image (half the half-width at most).
  const double half_width_m = 0.5 * in.width_px * cam.z() / in.fx_px;
  if (c.adapt.test_motion.amplitude_m > 0.5 * half_width_m) {
    std::ostringstream os;
    os << "the line would leave the middle of the image: at most " << 0.5 * half_width_m
       << " m at this camera height";
    r.inconsistent("adapt.test_motion.amplitude_m", os.str());
  }
  const double row = in.cy_px + in.fy_px * ahead / cam.z();
  if (row + 1.0 > in.height_px - 1) {
    std::ostringstream os;
    os << "look-ahead step " << c.cycle.upper.lookahead_steps << " at " << fastest
       << " m/s maps to image row " << std::fixed << std::setprecision(1) << row
       << ", outside the image (height " << in.height_px << ")";
    r.inconsistent("vision.lookahead_steps", os.str());
  }
}

}  // namespace linetrack::firmware
