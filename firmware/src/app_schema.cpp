#include "app_schema.hpp"

#include <arpa/inet.h>

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

#include "linetrack/control/kinematics.hpp"

namespace linetrack::firmware {
namespace {

std::array<double, 6> six(const std::vector<double>& v) {
  std::array<double, 6> a{};
  for (std::size_t i = 0; i < 6 && i < v.size(); ++i) {
    a[i] = v[i];
  }
  return a;
}

control::JointVector joint_vector(const std::vector<double>& v) {
  control::JointVector q = control::JointVector::Zero();
  for (std::size_t i = 0; i < 6 && i < v.size(); ++i) {
    q[static_cast<Eigen::Index>(i)] = v[i];
  }
  return q;
}

control::Vec3 vec3(const std::vector<double>& v) {
  return v.size() == 3 ? control::Vec3(v[0], v[1], v[2]) : control::Vec3::Zero();
}

control::Pose pose_from(const std::vector<double>& xyz, const std::vector<double>& rpy) {
  control::Pose p = control::Pose::Identity();
  p.translation() = vec3(xyz);
  if (rpy.size() == 3) {
    p.linear() = (Eigen::AngleAxisd(rpy[2], control::Vec3::UnitZ()) *
                  Eigen::AngleAxisd(rpy[1], control::Vec3::UnitY()) *
                  Eigen::AngleAxisd(rpy[0], control::Vec3::UnitX()))
                     .toRotationMatrix();
  }
  return p;
}

/// robot.*: kinematics, limits, tool and camera mount.
void read_robot(ConfigReader& r, AppConfig& c) {
  auto& dh = c.cycle.dh;
  dh.a = six(r.numbers("robot.dh.a_m", 6, {-5.0, 5.0}));
  dh.d = six(r.numbers("robot.dh.d_m", 6, {-5.0, 5.0}));
  dh.alpha = six(r.numbers("robot.dh.alpha_rad", 6, {-4.0, 4.0}));
  dh.theta_offset =
      six(r.numbers("robot.dh.theta_offset_rad", 6, {-7.0, 7.0}, std::vector<double>(6, 0.0)));
  auto& lim = c.cycle.limits;
  lim.position_min = joint_vector(r.numbers("robot.limits.position_min_rad", 6, {-7.0, 7.0}));
  lim.position_max = joint_vector(r.numbers("robot.limits.position_max_rad", 6, {-7.0, 7.0}));
  lim.velocity_max = joint_vector(r.numbers("robot.limits.velocity_rad_s", 6, kPositive));
  lim.acceleration_max = joint_vector(r.numbers("robot.limits.acceleration_rad_s2", 6, kPositive));
  c.home_joints = joint_vector(r.numbers("robot.home_joints_rad", 6, {-7.0, 7.0}));
  c.cycle.mount.flange_to_tcp = pose_from(
      r.numbers("robot.tool.flange_to_tcp_m", 3, {-2.0, 2.0}),
      r.numbers("robot.tool.flange_to_tcp_rpy_rad", 3, {-4.0, 4.0}, std::vector<double>(3, 0.0)));
  c.cycle.mount.flange_to_camera =
      pose_from(r.numbers("robot.camera_mount.flange_to_camera_m", 3, {-2.0, 2.0}),
                r.numbers("robot.camera_mount.flange_to_camera_rpy_rad", 3, {-4.0, 4.0},
                          std::vector<double>(3, 0.0)));
}

/// camera.*: nominal intrinsics and the camera driver (the simulated camera has the same).
void read_camera(ConfigReader& r, AppConfig& c, double period_s) {
  auto& in = c.cycle.intrinsics;
  in.width_px = static_cast<int>(r.integer("camera.width_px", 16, 4096));
  in.height_px = static_cast<int>(r.integer("camera.height_px", 16, 4096));
  const auto focal = r.numbers("camera.focal_length_px", 2, kPositive);
  in.fx_px = focal[0];
  in.fy_px = focal[1];
  const auto pp = r.numbers("camera.principal_point_px", 2, kAny,
                            std::vector<double>{(in.width_px - 1) * 0.5, (in.height_px - 1) * 0.5});
  in.cx_px = pp[0];
  in.cy_px = pp[1];
  {
    const auto d = r.numbers("camera.distortion", 4, {-1.0, 1.0}, std::vector<double>(4, 0.0));
    in.distortion = vision::Distortion{d[0], d[1], d[2], d[3]};
  }
  in.line_time_s = r.number("camera.line_time_s", {0.0, 1e-4}, 0.0);
  c.sim.exposure_s = r.number("camera.exposure_s", {1e-6, 0.1}, 0.002);
  c.sim.latency_steps = static_cast<std::size_t>(r.integer("camera.latency_steps", 0, 16, 1));
  {
    // The camera's interval in loop (robot) cycles: vision and the upper level run on the
    // camera's grid, the feedforward on the robot's.
    // (at least 1 also when the reader goes on after an out-of-range value)
    const auto n = static_cast<std::size_t>(
        std::max<std::int64_t>(r.integer("camera.every_cycles", 1, 16, 1), 1));
    c.cycle.upper.stride = n;
    c.sim.every_cycles = n;
  }
  {
    c.camera.triggered = r.boolean("camera.triggered", false);
    c.camera.pulse_slot_shift = r.integer("camera.fault_injection.pulse_slot_shift", -16, 16, 0);
    const std::string kind = r.string("camera.driver", std::string("sim"));
    if (kind == "aravis") {
      c.camera.kind = CameraKind::kAravis;
    } else if (kind == "v4l2") {
      c.camera.kind = CameraKind::kV4l2;
    } else if (kind != "sim" && r.strict()) {
      r.out_of_range("camera.driver", "'" + kind + "' is not one of: sim, aravis, v4l2");
    }
    auto& a = c.camera.aravis;
    a.device = r.string("camera.aravis.device", std::string("127.0.0.1"));
    a.interface = r.string("camera.aravis.interface", std::string());
    if (in_addr ip{}; !a.interface.empty() && inet_pton(AF_INET, a.device.c_str(), &ip) != 1) {
      r.inconsistent("camera.aravis.interface",
                     "needs camera.aravis.device to be the camera's IPv4 address (it is opened "
                     "on the interface without discovery), not '" +
                         a.device + "'");
    }
    a.width = in.width_px;
    a.height = in.height_px;
    const auto roi =
        r.numbers("camera.aravis.offset_px", 2, {0.0, 65535.0}, std::vector<double>{0, 0});
    a.offset_x = static_cast<int>(roi[0]);
    a.offset_y = static_cast<int>(roi[1]);
    a.exposure_s = c.sim.exposure_s;
    a.gain = r.number("camera.aravis.gain", {-1.0, 1000.0}, -1.0);
    a.trigger = r.string("camera.aravis.trigger", std::string("Software"));
    a.packet_size = static_cast<int>(r.integer("camera.aravis.packet_size", 0, 16384, 0));
    a.packet_resend = r.boolean("camera.aravis.packet_resend", true);
    a.frame_timeout = std::chrono::nanoseconds(static_cast<std::int64_t>(
        std::llround(r.number("camera.aravis.frame_timeout_s", {1e-3, 10.0}, 0.2) * 1e9)));
    a.buffers = static_cast<std::size_t>(r.integer("camera.aravis.buffers", 2, 256, 8));
    // A frame not complete within a period is of no use to the loop: give it up then, so that
    // it does not hold back the next one (frames come in order).
    auto& v = c.camera.v4l2;
    v.device = r.string("camera.v4l2.device", std::string("/dev/video0"));
    v.width = in.width_px;
    v.height = in.height_px;
    v.pixel_format = r.string("camera.v4l2.pixel_format", std::string("GREY"));
    if (v.pixel_format != "GREY" && v.pixel_format != "YUYV" && r.strict()) {
      r.out_of_range("camera.v4l2.pixel_format",
                     "'" + v.pixel_format + "' is not one of: GREY, YUYV");
    }
    v.buffers = static_cast<std::size_t>(r.integer("camera.v4l2.buffers", 2, 64, 4));
    v.priority = static_cast<int>(
        r.integer("camera.v4l2.capture_priority", 0, 98, std::max(0, c.executive.priority - 5)));
    if (v.priority >= c.executive.priority && c.executive.priority > 0) {
      r.inconsistent("camera.v4l2.capture_priority",
                     "must be below loop.priority: the capture thread must never delay the loop");
    }
    v.frame_rate_hz = 1.0 / period_s;
    v.exposure_s = c.sim.exposure_s;
    v.set_exposure = r.boolean("camera.v4l2.set_exposure", true);
    v.gain = r.number("camera.v4l2.gain", {-1.0, 1e6}, -1.0);
    v.embedded_info = r.boolean("camera.v4l2.embedded_info", false);
    v.readout = to_ns(r.number("camera.v4l2.readout_s", {0.0, 1.0}, 0.0));
    {
      // "id:value,id:value" (ids decimal or 0x hex), e.g. a device's own controls.
      const std::string list = r.string("camera.v4l2.controls", std::string());
      std::size_t pos = 0;
      while (r.strict() && pos < list.size()) {
        const std::size_t end = std::min(list.find(',', pos), list.size());
        const std::string item = list.substr(pos, end - pos);
        const std::size_t colon = item.find(':');
        try {
          if (colon == std::string::npos) {
            throw std::invalid_argument("no ':'");
          }
          std::size_t used = 0;
          const unsigned long id = std::stoul(item.substr(0, colon), &used, 0);
          const std::string value_text = item.substr(colon + 1);
          std::size_t used_v = 0;
          const long value = std::stol(value_text, &used_v, 0);
          if (used != colon || used_v != value_text.size() || id > 0xFFFFFFFFUL) {
            throw std::invalid_argument("trailing characters");
          }
          v.controls.emplace_back(static_cast<std::uint32_t>(id), static_cast<std::int32_t>(value));
        } catch (const std::exception&) {
          r.out_of_range("camera.v4l2.controls",
                         "'" + item + "' is not 'id:value' (e.g. 0x00f0f001:2)");
        }
        pos = end + 1;
      }
    }
    a.frame_retention = to_ns(r.number("camera.aravis.frame_retention_s", {1e-3, 10.0}, period_s));
    a.packet_timeout = to_ns(
        r.number("camera.aravis.packet_timeout_s", {1e-4, 10.0}, std::min(0.02, period_s / 4)));
    {
      const std::string clock = r.string("camera.aravis.clock", std::string("host"));
      if (clock == "free") {
        a.clock = drivers::DeviceClock::kFree;
      } else if (clock != "host" && r.strict()) {
        r.out_of_range("camera.aravis.clock", "'" + clock + "' is not one of: host, free");
      }
    }
    a.max_stamp_error =
        to_ns(r.number("camera.max_stamp_error_s", {1e-6, 1.0}, std::min(0.002, period_s / 4)));
    a.stamp_delay = to_ns(r.number("camera.stamp_delay_s", {0.0, 1.0}, 0.0));
    if (a.max_stamp_error * 4 > c.cycle.period) {
      r.inconsistent("camera.max_stamp_error_s",
                     "must be at most a quarter of loop.period_s (a wider window could hold "
                     "two triggers, or a frame exposed in the next slot)");
    }
    a.trigger_priority = static_cast<int>(
        r.integer("camera.aravis.trigger_priority", 0, 98, std::max(0, c.executive.priority - 1)));
    a.stream_priority = static_cast<int>(
        r.integer("camera.aravis.stream_priority", 0, 98, std::max(0, c.executive.priority - 5)));
    if (a.stream_priority >= c.executive.priority && c.executive.priority > 0) {
      r.inconsistent("camera.aravis.stream_priority",
                     "must be below loop.priority: Aravis' stream thread does GLib and network "
                     "work, which must never delay the loop");
    }
    if (a.trigger_priority >= c.executive.priority && c.executive.priority > 0) {
      r.inconsistent("camera.aravis.trigger_priority",
                     "must be below loop.priority: the software trigger does GLib and GVCP "
                     "work, which must never delay the loop");
    }
  }
}

/// cell.*: the work frame and the programmed path.
void read_cell(ConfigReader& r, AppConfig& c) {
  auto& ref = c.cycle.reference;
  const auto origin = r.numbers("cell.work_frame.origin_m", 3, {-5.0, 5.0});
  const double yaw = r.number("cell.work_frame.yaw_rad", {-7.0, 7.0}, 0.0);
  ref.work_frame = pose_from(origin, {0.0, 0.0, yaw});
  ref.tcp_height_m = r.number("cell.reference.tcp_height_m", kPositive);
  ref.start_m = r.number("cell.reference.start_m", {-5.0, 5.0});
  ref.end_m = r.number("cell.reference.end_m", {-5.0, 5.0});
  ref.accel_mps2 = r.number("cell.reference.accel_mps2", {0.01, 50.0}, 3.0);
  ref.start_delay_s = r.number("cell.reference.start_delay_s", {0.0, 10.0}, 0.2);
  // The programmed speed is the controller's (the cell's), not the simulator's.
  ref.speed_mps = r.number("cell.reference.speed_mps", {0.001, 5.0}, 0.7);
  r.moved("sim.speed_mps", "cell.reference.speed_mps");
  c.cycle.time_scaling = r.boolean("cell.reference.time_scaling", false);
  auto& plan = c.cycle.speed_plan;
  plan.jerk_mps3 = r.number("cell.reference.jerk_mps3", {0.1, 10000.0}, 30.0);
  plan.min_bend_radius_m = r.number("cell.reference.min_bend_radius_m", {0.001, 100.0}, 0.1);
  plan.limit_fraction = r.number("cell.reference.limit_fraction", {0.05, 1.0}, 0.6);
  plan.brake_fraction = r.number("cell.reference.brake_fraction", {0.05, 0.95}, 0.5);
}

/// vision.lookahead_steps: auto. As many camera steps as fit the image at the programmed speed:
/// the farthest row at most kAutoLookaheadFill of the way from the principal row to the last
/// row that can be read (the extractor reads two), at the nominal camera height of the start
/// pose (eq. 8 through the pinhole; a barrel lens moves the row inward). The margin leaves room
/// for what the plan does not know at set-up: the camera's height over an uneven plane, the
/// rows a corrected time offset moves. At least 1, at most what kMaxLookahead allows.
std::size_t auto_lookahead_steps(const AppConfig& c, double period_s) {
  const auto stride = std::max<std::size_t>(c.cycle.upper.stride, 1);
  const std::size_t most = control::kMaxLookahead / stride;
  const auto& in = c.cycle.intrinsics;
  const control::ArmKinematics kin(c.cycle.dh);
  const control::ReferencePath path(c.cycle.reference);
  const control::CameraModule camera(kin, c.cycle.mount, c.cycle.reference.work_frame);
  control::UpperLevel upper(path, camera, c.cycle.upper, c.cycle.period);
  upper.reset_rt(0.0);
  const control::Vec3 cam =
      c.cycle.reference.work_frame.inverse() *
      (upper.desired_flange_rt(0) * c.cycle.mount.flange_to_camera).translation();
  const double step_m = c.cycle.reference.speed_mps * period_s * static_cast<double>(stride);
  const double rows = kAutoLookaheadFill * (in.height_px - 2.0 - in.cy_px);
  if (!(cam.z() > 0.0) || !(in.fy_px > 0.0) || !(step_m > 0.0) || !(rows > 0.0)) {
    return 1;  // refused by the consistency checks (or a recording pass)
  }
  const double n = std::floor(rows * cam.z() / in.fy_px / step_m);
  return std::clamp<std::size_t>(
      n >= static_cast<double>(most) ? most : static_cast<std::size_t>(n), 1, most);
}

/// vision.*, trigger.*: the extractor, missing frames, the camera trigger.
void read_vision(ConfigReader& r, AppConfig& c, double period_s) {
  const auto& ref = c.cycle.reference;
  const std::optional<std::int64_t> steps = r.integer_or_auto(
      "vision.lookahead_steps", 0, static_cast<std::int64_t>(control::kMaxLookahead));
  c.cycle.upper.lookahead_steps =
      steps ? static_cast<std::size_t>(*steps) : auto_lookahead_steps(c, period_s);
  // The default is what the loop takes (63 rows over camera.every_cycles). Where the rows are
  // in effect (time scaling, look-ahead auto) a larger value is refused naming the key, not cut
  // silently; elsewhere it is not read by the loop and another camera.every_cycles must not
  // make it an error.
  const auto most_rows = static_cast<std::int64_t>(control::kMaxLookahead /
                                                   std::max<std::size_t>(c.cycle.upper.stride, 1));
  const auto scaled_rows = static_cast<std::size_t>(r.integer(
      "vision.time_scaling_rows", 0, static_cast<std::int64_t>(control::kMaxLookahead), most_rows));
  if (!steps && c.cycle.time_scaling && scaled_rows > static_cast<std::size_t>(most_rows)) {
    r.inconsistent("vision.time_scaling_rows",
                   std::to_string(scaled_rows) + " rows with camera.every_cycles " +
                       std::to_string(c.cycle.upper.stride) + " exceed the " +
                       std::to_string(most_rows) + " the loop takes (63 / camera.every_cycles)");
  }
  if (!steps && c.cycle.time_scaling) {
    // Time scaling: the plan runs slower than the set speed where it must, so rows for the set
    // speed alone would be too few (sim-paper at 1.6 m/s: 3). The steps the plan commits (the
    // feedforward's horizon and the camera's latency) must stay in view: the plan is capped at
    // the speed at which they fill what the set speed's rows would.
    const auto stride = std::max<std::size_t>(c.cycle.upper.stride, 1);
    const std::size_t horizon =
        (c.identify.future_taps + c.sim.latency_steps + stride - 1) / stride;
    const std::size_t set = c.cycle.upper.lookahead_steps;
    const std::size_t most = control::kMaxLookahead / stride;
    const double reach_steps = c.cycle.reference.speed_mps * static_cast<double>(set);
    const std::size_t at_steps = std::min(std::max(set, horizon), most);
    const double cap =
        std::min(c.cycle.reference.speed_mps, reach_steps / static_cast<double>(at_steps));
    if (scaled_rows == 0) {
      // The rows at the plan's steps (eq. 8 with the planned s(t)), spread to at least one step
      // at that cap apart where the plan is slower (a grid of 4.5 mm on sim-fast, 15 mm on
      // sim-paper).
      c.cycle.upper.lookahead_steps = at_steps;
      c.cycle.upper.grid_speed_mps = cap;
    } else {
      // vision.time_scaling_rows rows one grid step apart over the same reach, whatever the
      // plan's speed: sim-fast's 63 measure the seen line every 1.3 mm. At 4.5 mm the frame's
      // cubic rounded a 25-degree kink by 1.2 mm, and a local fit over so few points met a
      // corner the plan had not slowed for (20 limited setpoints).
      const std::size_t rows = scaled_rows;
      c.cycle.upper.lookahead_steps = rows;
      c.cycle.upper.grid_speed_mps =
          std::min(c.cycle.reference.speed_mps, reach_steps / static_cast<double>(rows));
      c.cycle.upper.max_plan_speed_mps = cap;
      c.cycle.upper.rows_on_grid = true;
    }
  }
  {
    const auto n = static_cast<std::int64_t>(c.cycle.upper.lookahead_steps);
    const auto latency = static_cast<std::int64_t>(c.sim.latency_steps);
    const auto every = static_cast<std::int64_t>(c.cycle.upper.stride);
    // Default: as long as the last frame's look-ahead reaches (at most 5 frames), the latency
    // in frames rounded up.
    c.cycle.max_missing_frames = static_cast<std::size_t>(
        r.integer("vision.max_missing_frames", 1, std::max<std::int64_t>(n, 1),
                  std::clamp<std::int64_t>(n - (latency + every - 1) / every, 1, 5)));
  }
  // Before the first frame: as long as the arm stands still at the start (and at least as long
  // as later).
  c.cycle.max_missing_first_frames = std::max<std::size_t>(
      c.cycle.max_missing_frames,
      static_cast<std::size_t>(std::llround(
          ref.start_delay_s / (period_s * static_cast<double>(c.cycle.upper.stride)))));
  auto& ex = c.cycle.extractor;
  ex.search_halfwidth_px = static_cast<int>(r.integer("vision.search_halfwidth_px", 3, 2048, 30));
  ex.min_contrast = r.number("vision.min_contrast", {1.0, 255.0}, 40.0);
  ex.min_width_px = r.number("vision.min_width_px", kNonNegative, 2.0);
  ex.max_width_px = r.number("vision.max_width_px", kPositive, 25.0);
  ex.max_width_deviation = r.number("vision.max_width_deviation", {0.0, 10.0}, 0.15);
  ex.edge_margin_px = r.number("vision.edge_margin_px", {0.0, 20.0}, 3.0);
  ex.glint_margin = r.number("vision.glint_margin", {0.0, 255.0}, 40.0);

  {
    // Trigger
    const auto ns = [](double s) {
      return std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(s * 1e9)));
    };
    const std::string kind = r.string("trigger.driver", std::string("sim"));
    if (kind == "gpiod") {
      c.trigger.kind = TriggerKind::kGpiod;
    } else if (kind != "sim" && r.strict()) {
      r.out_of_range("trigger.driver", "'" + kind + "' is not one of: sim, gpiod");
    }
    auto& g = c.trigger.gpiod;
    g.chip = r.string("trigger.chip", std::string("gpiochip0"));
    g.output_line = static_cast<unsigned>(r.integer("trigger.output_line", 0, 511, 0));
    // Defaults that fit any loop period: a pulse of at most a quarter, a window of at most
    // half of it.
    g.pulse_width =
        ns(r.number("trigger.pulse_width_s", {1e-6, 0.5}, std::min(0.001, period_s / 4)));
    g.offset = ns(r.number("trigger.offset_s", {0.0, 1.0}, 0.0));
    g.strobe_line = static_cast<int>(r.integer("trigger.strobe_line", -1, 511, -1));
    g.strobe_window =
        ns(r.number("trigger.strobe_window_s", {1e-5, 1.0}, std::min(0.010, period_s / 2)));
    g.edge_delivery = ns(r.number("trigger.edge_delivery_s", {0.0, 1.0}, 0.005));
    g.exposure_delay = ns(r.number("trigger.exposure_delay_s", {0.0, 0.5}, 0.0));
    g.priority = static_cast<int>(r.integer("trigger.priority", 0, 99, 85));
    auto& sm = c.trigger.sim;
    sm.offset = g.offset;
    sm.strobe_wired = r.boolean("trigger.sim.strobe_wired", true);
    sm.strobe_window = g.strobe_window;
    sm.exposure_delay = g.exposure_delay;
    const double window_s = static_cast<double>(g.strobe_window.count()) * 1e-9;
    sm.strobe_delay =
        ns(r.number("trigger.sim.strobe_delay_s", {0.0, 1.0}, std::min(0.0015, window_s / 2)));
    sm.strobe_jitter =
        ns(r.number("trigger.sim.strobe_jitter_s", {0.0, 0.1}, std::min(0.0001, window_s / 10)));
    sm.missing_every =
        static_cast<std::uint64_t>(r.integer("trigger.sim.missing_every", 0, 1000000, 0));
    sm.extra_every =
        static_cast<std::uint64_t>(r.integer("trigger.sim.extra_every", 0, 1000000, 0));
  }
}

/// robot.rsi.*: KUKA RSI (the ethernet file itself is loaded by check_consistency).
void read_rsi(ConfigReader& r, AppConfig& c) {
  auto& k = c.rsi.robot;
  c.rsi.config_file =
      r.string("robot.rsi.config_file", std::string("rsi/linetrack_axis_corrections.xml"));
  k.listen_address = r.string("robot.rsi.listen_address", std::string(""));
  k.controller_address = r.string("robot.rsi.controller_address", std::string("127.0.0.1"));
  const std::string mode = r.string("robot.rsi.mode", std::string("absolute"));
  if (mode == "relative") {
    k.mode = drivers::rsi::CorrectionMode::kRelative;
  } else if (mode != "absolute" && r.strict()) {
    r.out_of_range("robot.rsi.mode", "'" + mode + "' is not one of: absolute, relative");
  }
  k.reply_budget = to_ns(r.number("robot.rsi.reply_budget_s", {1e-5, 1.0}, 0.001));
  k.max_missing = static_cast<std::uint32_t>(r.integer("robot.rsi.max_missing", 1, 100000, 10));
  k.connect_timeout = to_ns(r.number("robot.rsi.connect_timeout_s", {0.01, 3600.0}, 10.0));
  k.correction_element = r.string("robot.rsi.correction_element", std::string("AK"));
  k.stop_tag = r.string("robot.rsi.stop_tag", std::string("Stop"));
  const auto sign = r.numbers("robot.rsi.axis_sign", 6, {-1.0, 1.0}, std::vector<double>(6, 1.0));
  const auto offset =
      r.numbers("robot.rsi.axis_offset_deg", 6, {-360.0, 360.0}, std::vector<double>(6, 0.0));
  for (std::size_t j = 0; j < 6; ++j) {
    k.axis_sign[j] = sign[j];
    k.axis_offset_deg[j] = offset[j];
  }
  k.correction_max_step_deg = r.number("robot.rsi.correction_max_step_deg", {0.0, 10.0, true}, 1.0);
  k.correction_max_total_deg =
      r.number("robot.rsi.correction_max_total_deg", {0.0, 360.0, true}, 90.0);
}

/// control.*, robot.interface and its drivers.
void read_control(ConfigReader& r, AppConfig& c) {
  c.cycle.feedforward_enabled = r.boolean("control.feedforward", true);
  c.feedforward_file = r.string("control.feedforward_file");
  {
    const std::string kind = r.string("robot.interface", std::string("sim"));
    if (kind == "canopen") {
      c.robot_interface = RobotInterfaceKind::kCanopen;
    } else if (kind == "rsi") {
      c.robot_interface = RobotInterfaceKind::kRsi;
    } else if (kind != "sim" && r.strict()) {
      r.out_of_range("robot.interface", "'" + kind + "' is not one of: sim, canopen, rsi");
    }
    auto& m = c.canopen.master;
    c.canopen.interface = r.string("robot.canopen.interface", std::string("vcan0"));
    c.canopen.bitrate =
        static_cast<std::uint32_t>(r.integer("robot.canopen.bitrate", 10000, 1000000, 1000000));
    const auto ids =
        r.numbers("robot.canopen.node_ids", 6, {1.0, 127.0}, std::vector<double>{1, 2, 3, 4, 5, 6});
    const auto counts = r.numbers("robot.canopen.counts_per_rev", 6, {16.0, 1e12},
                                  std::vector<double>(6, 1048576.0));
    const auto gear =
        r.numbers("robot.canopen.gear_ratio", 6, {1e-3, 1e4}, std::vector<double>(6, 1.0));
    for (std::size_t j = 0; j < 6; ++j) {
      m.node_ids[j] = static_cast<std::uint8_t>(ids[j]);
      m.counts_per_rev[j] = counts[j];
      m.gear_ratio[j] = gear[j];
    }
    m.tpdo_deadline_fraction = r.number("robot.canopen.tpdo_deadline_fraction", {0.05, 0.95}, 0.5);
    m.sync_window_fraction = r.number("robot.canopen.sync_window_fraction", {0.1, 0.95}, 0.8);
    m.missed_tpdo_limit =
        static_cast<std::uint32_t>(r.integer("robot.canopen.missed_tpdo_limit", 1, 1000, 3));
    m.heartbeat_ms =
        static_cast<std::uint16_t>(r.integer("robot.canopen.heartbeat_ms", 1, 10000, 50));
    m.heartbeat_timeout_ms =
        static_cast<std::uint16_t>(r.integer("robot.canopen.heartbeat_timeout_ms", 1, 60000, 150));
    m.sdo_timeout =
        std::chrono::milliseconds(r.integer("robot.canopen.sdo_timeout_ms", 1, 60000, 200));
    m.boot_timeout =
        std::chrono::milliseconds(r.integer("robot.canopen.boot_timeout_ms", 1, 600000, 3000));
    m.quick_stop_decel_rad_s2 =
        r.number("robot.canopen.quick_stop_decel_rad_s2", {0.0, 1e4, true}, 8.0);
    m.extrapolation_periods = static_cast<std::uint8_t>(
        r.integer("robot.canopen.setpoint_loss.extrapolation_periods", 0, 255, 2));
    m.inject_jump_at_cycle =
        r.integer("robot.canopen.fault_injection.setpoint_jump_cycle", -1, 1000000000, -1);
    m.inject_jump_rad =
        r.number("robot.canopen.fault_injection.setpoint_jump_rad", {-1.0, 1.0}, 0.01);
  }
  read_rsi(r, c);
  const std::string fusion = r.string("control.fusion", std::string("newest"));
  if (fusion == "mean") {
    c.cycle.upper.fusion = control::Fusion::kMean;
  } else if (fusion != "newest" && r.strict()) {
    r.out_of_range("control.fusion", "'" + fusion + "' is not one of: newest, mean");
  }
  c.cycle.limit_margin = r.number("control.limit_margin", {0.0, 0.5}, 0.02);
  c.cycle.upper.smoothing_degree =
      static_cast<int>(r.integer("control.smoothing_degree", -1, 3, -1));
  c.cycle.upper.smoothing_halfwidth_m = r.number("control.smoothing_halfwidth_m", {0.0, 0.5}, 0.0);
}

/// identify.*: the excitation run.
void read_identify(ConfigReader& r, AppConfig& c) {
  auto& id = c.identify;
  id.duration_s = r.number("identify.duration_s", {1.0, 3600.0}, 30.0);
  id.amplitude_rad = r.number("identify.amplitude_rad", {1e-5, 0.5}, 0.02);
  id.min_frequency_hz = r.number("identify.min_frequency_hz", kPositive, 0.2);
  id.max_frequency_hz = r.number("identify.max_frequency_hz", kPositive, 6.0);
  id.future_taps = static_cast<std::size_t>(
      r.integer("identify.future_taps", 1, static_cast<std::int64_t>(control::kMaxFutureTaps), 6));
  id.past_taps = static_cast<std::size_t>(
      r.integer("identify.past_taps", 0, static_cast<std::int64_t>(control::kMaxPastTaps), 2));
  id.cross_taps = static_cast<std::size_t>(
      r.integer("identify.cross_taps", 0,
                static_cast<std::int64_t>(std::min(control::kMaxCrossTaps, id.future_taps)), 0));
  id.ridge = r.number("identify.ridge", {0.0, 1.0}, 1e-6);
  id.prior_weight = r.number("identify.prior_weight", {1e-9, 1e3}, 1e-3);
  id.seed = static_cast<std::uint64_t>(
      r.integer("identify.seed", 0, std::numeric_limits<std::int64_t>::max(), 7));
}

/// sim.*: the simulated cell and its truth.
void read_sim(ConfigReader& r, AppConfig& c, double period_s) {
  auto& s = c.sim;
  s.seed = static_cast<std::uint64_t>(
      r.integer("sim.seed", 0, std::numeric_limits<std::int64_t>::max(), 1));
  {
    const double from_s = r.number("sim.drop_frames_from_s", {-1.0, 1e6}, -1.0);
    c.sim.drop_frames_from =
        from_s < 0.0 ? -1 : static_cast<std::int64_t>(std::llround(from_s / period_s));
    c.sim.drop_frames = r.integer("sim.drop_frames", 0, 1000000, 0);
    const double fault_s = r.number("sim.camera_fault_from_s", {-1.0, 1e6}, -1.0);
    c.sim.camera_fault_from =
        fault_s < 0.0 ? -1 : static_cast<std::int64_t>(std::llround(fault_s / period_s));
  }
  s.dh = c.cycle.dh;
  s.limits = c.cycle.limits;
  s.mount = c.cycle.mount;
  s.work_frame = c.cycle.reference.work_frame;
  s.intrinsics = c.cycle.intrinsics;
  const auto dead = r.integer("sim.robot.dead_time_steps", 2, 16, 2);
  const auto bw = r.numbers("sim.robot.bandwidth_hz", 6, {0.1, 100.0});
  const auto damping = r.numbers("sim.robot.damping", 6, {0.05, 5.0});
  for (std::size_t j = 0; j < 6; ++j) {
    s.joints[j].dead_time_steps = static_cast<std::size_t>(dead);
    s.joints[j].bandwidth_hz = bw[j];
    s.joints[j].damping = damping[j];
  }
  {
    // The arm: linear lags (unit tests) or rigid bodies under a vendor servo (docs/arm.md).
    const std::string model = r.string("sim.robot.model", std::string("linear"));
    if (model == "mujoco") {
      s.arm_model = drivers::sim::ArmModel::kMujoco;
    } else if (model != "linear" && r.strict()) {
      r.out_of_range("sim.robot.model", "'" + model + "' is not one of: linear, mujoco");
    }
    auto& m = s.mujoco;
    m.model_file = r.string("sim.robot.mujoco.model_file", std::string("arm/kr6_class.xml"));
    m.servo_rate_hz = r.number("sim.robot.mujoco.servo_rate_hz", {100.0, 100000.0}, 2000.0);
    m.dead_time_steps = static_cast<std::size_t>(dead);
    // Defaults: velocity loops at 25 Hz on the home pose's inertia of config/arm/kr6_class.xml,
    // integral corner 8 Hz, position loops 4 Hz (docs/arm.md).
    const auto kp = r.numbers("sim.robot.mujoco.position_gain_per_s", 6, {0.1, 1000.0},
                              std::vector<double>(6, 25.1));
    const auto kv = r.numbers("sim.robot.mujoco.velocity_gain_nms", 6, {0.0, 1e6},
                              std::vector<double>{8900.0, 6300.0, 1700.0, 64.0, 46.0, 13.5});
    const auto ti = r.numbers("sim.robot.mujoco.velocity_integral_time_s", 6, {0.0, 10.0},
                              std::vector<double>(6, 0.02));
    const auto ff = r.numbers("sim.robot.mujoco.velocity_feedforward", 6, {0.0, 2.0},
                              std::vector<double>(6, 1.0));
    const auto tau = r.numbers("sim.robot.mujoco.torque_limit_nm", 6, {1.0, 1e5},
                               std::vector<double>{1500.0, 1500.0, 800.0, 150.0, 150.0, 80.0});
    for (std::size_t j = 0; j < 6; ++j) {
      m.joints[j] = drivers::sim::JointServoConfig{kp[j], kv[j], ti[j], ff[j], tau[j]};
    }
    // 0: a rigid gear (the default); docs/arm.md gives the values of the shipped configs.
    const auto k = r.numbers("sim.robot.mujoco.joint_stiffness_nm_per_rad", 6, {0.0, 1e8},
                             std::vector<double>(6, 0.0));
    const auto d = r.numbers("sim.robot.mujoco.joint_spring_damping_nms_per_rad", 6, {0.0, 1e6},
                             std::vector<double>(6, 0.0));
    for (std::size_t j = 0; j < 6; ++j) {
      m.joint_stiffness[j] = k[j];
      m.joint_spring_damping[j] = d[j];
      if (k[j] == 0.0 && d[j] > 0.0) {
        r.inconsistent(
            "sim.robot.mujoco.joint_spring_damping_nms_per_rad[" + std::to_string(j) + "]",
            "damps a rigid gear (joint_stiffness_nm_per_rad 0)");
      }
    }
  }
  s.substeps = static_cast<std::size_t>(r.integer("sim.robot.substeps", 1, 1000, 20));
  s.setpoint_loss_extrapolation = static_cast<std::size_t>(
      r.integer("sim.robot.setpoint_loss_extrapolation_cycles", 0, 255, 2));
  s.encoder_counts_per_rev = r.number("sim.robot.encoder_counts_per_rev", {16.0, 1e12}, 1048576.0);
  s.encoder_noise_rad = r.number("sim.robot.encoder_noise_rad", {0.0, 0.01}, 1e-6);
  {
    // The true lens: the nominal distortion (camera.distortion, what the controller knows) plus
    // the calibration's error (what it does not).
    const auto e =
        r.numbers("sim.camera.distortion_error", 4, {-1.0, 1.0}, std::vector<double>(4, 0.0));
    vision::Distortion& d = s.intrinsics.distortion;
    d = vision::Distortion{d.k1 + e[0], d.k2 + e[1], d.p1 + e[2], d.p2 + e[3]};
  }
  // The true rolling shutter: the nominal line time (camera.line_time_s) plus its error.
  s.intrinsics.line_time_s += r.number("sim.camera.line_time_error_s", {-1e-4, 1e-4}, 0.0);
  s.render.noise_sigma = r.number("sim.camera.noise_sigma", {0.0, 100.0}, 2.0);
  s.render.background = r.number("sim.camera.background_grey", {0.0, 255.0}, 200.0);
  s.render.line_grey = r.number("sim.camera.line_grey", {0.0, 255.0}, 40.0);
  s.render.blur_sigma_px = r.number("sim.camera.blur_sigma_px", {0.05, 20.0}, 0.8);
  s.render.vignetting = r.number("sim.camera.vignetting", {0.0, 0.95}, 0.0);
  s.render.illumination_gradient = r.number("sim.camera.illumination_gradient", {-1.0, 1.0}, 0.0);
  s.render.background_texture = r.number("sim.camera.background_texture", {0.0, 0.5}, 0.0);
  s.motion_blur_samples = static_cast<std::size_t>(
      r.integer("sim.camera.motion_blur_samples", 1,
                static_cast<std::int64_t>(drivers::sim::kMaxMotionSamples), 1));
  c.camera.serve_gige = r.boolean("sim.gige.serve", false);
  c.camera.gige.serial = r.string("sim.gige.serial", std::string("LT-SIM"));
  c.camera.gige.lost_ratio = r.number("sim.gige.lost_ratio", {0.0, 0.5}, 0.0);
  c.camera.gige.priority = static_cast<int>(
      r.integer("sim.gige.priority", 0, 98, std::max(0, c.executive.priority - 10)));
  {
    auto& g = c.camera.gige;
    g.gpio_sim_dir = r.string("sim.gige.gpio_sim_dir", std::string());
    g.trigger_line = static_cast<int>(r.integer("sim.gige.trigger_line", 0, 511, 0));
    g.strobe_line = static_cast<int>(r.integer("sim.gige.strobe_line", -1, 511, -1));
    g.strobe_delay = to_ns(r.number("sim.gige.strobe_delay_s", {0.0, 0.1}, 0.002));
    if (g.strobe_line >= 0 && g.strobe_line == g.trigger_line) {
      r.inconsistent("sim.gige.strobe_line", "must differ from sim.gige.trigger_line");
    }
  }
  c.camera.serve_v4l2 = r.boolean("sim.v4l2.serve", false);
  c.camera.v4l2_output.device = r.string("sim.v4l2.device", std::string("/dev/video1"));
  c.camera.v4l2_output.buffers = static_cast<std::size_t>(r.integer("sim.v4l2.buffers", 2, 64, 4));
  c.camera.v4l2_output.priority = static_cast<int>(r.integer("sim.v4l2.priority", 0, 98, 0));
  c.camera.v4l2_output.frame_rate_hz = 1.0 / period_s;
  {
    auto& o = c.camera.v4l2_output;
    o.gpio_sim_dir = r.string("sim.v4l2.gpio_sim_dir", std::string());
    o.trigger_line = static_cast<int>(r.integer("sim.v4l2.trigger_line", 0, 511, 0));
    o.strobe_line = static_cast<int>(r.integer("sim.v4l2.strobe_line", -1, 511, -1));
    o.strobe_delay = to_ns(r.number("sim.v4l2.strobe_delay_s", {0.0, 0.1}, 0.002));
    o.stamp_shift_slots = r.integer("sim.v4l2.stamp_shift_slots", -4, 4, 0);
    if (o.strobe_line >= 0 && o.strobe_line == o.trigger_line) {
      r.inconsistent("sim.v4l2.strobe_line", "must differ from sim.v4l2.trigger_line");
    }
  }
  {
    // "7,33": ticks whose frames the output leaves out (fault injection).
    const std::string list = r.string("sim.v4l2.skip_ticks", std::string());
    std::size_t pos = 0;
    while (r.strict() && pos < list.size()) {
      const std::size_t end = std::min(list.find(',', pos), list.size());
      const std::string item = list.substr(pos, end - pos);
      std::size_t used = 0;
      long long t = -1;
      try {
        t = std::stoll(item, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != item.size() || t < 0) {
        r.out_of_range("sim.v4l2.skip_ticks", "'" + item + "' is not a tick (0, 1, ...)");
      }
      c.camera.v4l2_output.skip_ticks.push_back(t);
      pos = end + 1;
    }
    std::sort(c.camera.v4l2_output.skip_ticks.begin(), c.camera.v4l2_output.skip_ticks.end());
  }
  s.render.line_width_m = r.number("sim.line.width_m", {1e-4, 0.1}, 0.003);
  s.line_points = r.points("sim.line.points", 2);
  {
    // Covered stretches as begin, end pairs along the line's x (m).
    const auto g = r.numbers("sim.line.gaps_m", 0, {-100.0, 100.0}, std::vector<double>{});
    if (r.strict() && (g.size() % 2 != 0 || g.size() / 2 > drivers::sim::kMaxLineGaps)) {
      r.inconsistent("sim.line.gaps_m", "must be begin, end pairs (at most 8 of them)");
    }
    s.render.gap_count = std::min(g.size() / 2, drivers::sim::kMaxLineGaps);
    for (std::size_t i = 0; i < s.render.gap_count; ++i) {
      const double b = g[2 * i];
      const double e = g[2 * i + 1];
      if (r.strict() && (!(e > b) || e - b > 0.2 || (i > 0 && b <= g[2 * i - 1]))) {
        r.inconsistent("sim.line.gaps_m[" + std::to_string(2 * i) + "]",
                       "each gap must end after it begins, be at most 0.2 m long and begin "
                       "after the previous one ends");
      }
      s.render.gaps[i] = drivers::sim::LineGap{b, e};
    }
  }
  s.render.line_texture = r.number("sim.line.texture", {0.0, 0.5}, 0.0);
  s.render.width_variation = r.number("sim.line.width_variation", {0.0, 0.5}, 0.0);
  s.render.glints_per_m = r.number("sim.line.glints_per_m", {0.0, 100.0}, 0.0);
  {
    // Straight cables across the line: x_m, angle_deg pairs.
    const auto k = r.numbers("sim.line.crossings", 0, {-100.0, 100.0}, std::vector<double>{});
    if (r.strict() && (k.size() % 2 != 0 || k.size() / 2 > drivers::sim::kMaxCrossings)) {
      r.inconsistent("sim.line.crossings", "must be x_m, angle_deg pairs (at most 4 of them)");
    }
    s.render.crossing_count = std::min(k.size() / 2, drivers::sim::kMaxCrossings);
    for (std::size_t i = 0; i < s.render.crossing_count; ++i) {
      const double x = k[2 * i];
      const double deg = k[2 * i + 1];
      if (r.strict() && (std::abs(deg) < 10.0 || std::abs(deg) > 90.0)) {
        r.inconsistent("sim.line.crossings[" + std::to_string(2 * i + 1) + "]",
                       "a crossing's angle to the x axis must be 10 to 90 degrees either way "
                       "(a cable nearly along the line does not cross it)");
      }
      if (r.strict() && !s.line_points.empty() &&
          (x < s.line_points.front()[0] || x > s.line_points.back()[0])) {
        r.inconsistent("sim.line.crossings[" + std::to_string(2 * i) + "]",
                       "must lie within the line's x range (sim.line.points)");
      }
      s.render.crossings[i] = drivers::sim::Crossing{x, deg * std::numbers::pi / 180.0};
    }
  }
  s.truth.time_offset_s = r.number("sim.truth.time_offset_s", {-0.5, 0.5}, 0.0);
  s.truth.optical_axis_rotation_rad =
      r.number("sim.truth.optical_axis_rotation_rad", {-0.5, 0.5}, 0.0);
  s.truth.scale_error = r.number("sim.truth.scale_error", {-0.5, 0.5}, 0.0);
  s.render.seed = s.seed;
}

/// adapt.*, evaluation.*.
/// live.*: the live view's server (firmware/live_server.hpp, docs/live.md).
void read_live(ConfigReader& r, AppConfig& c) {
  c.live_enabled = r.boolean("live.enabled", false);
  c.live.address = r.string("live.address", std::string("127.0.0.1"));
  c.live.port = static_cast<std::uint16_t>(r.integer("live.port", 0, 65535, 8765));
  c.live.token = r.string("live.token", std::string());
  c.live.max_clients = static_cast<std::size_t>(r.integer("live.max_clients", 1, 64, 4));
  c.live.send_buffer_bytes =
      static_cast<std::size_t>(r.integer("live.send_buffer_kb", 16, 1 << 20, 4096)) * 1024U;
  c.live_image_every = static_cast<std::size_t>(r.integer("live.image_every", 1, 10000, 10));
  c.live_image_scale = static_cast<int>(r.integer("live.image_scale", 1, 16, 4));
  if (!r.strict()) {
    return;
  }
  in_addr v4{};
  in6_addr v6{};
  const bool v4_ok = inet_pton(AF_INET, c.live.address.c_str(), &v4) == 1;
  if (!v4_ok && inet_pton(AF_INET6, c.live.address.c_str(), &v6) != 1) {
    r.out_of_range("live.address", "'" + c.live.address + "' is not an IPv4 or IPv6 address");
  }
  const bool loopback = v4_ok ? (ntohl(v4.s_addr) >> 24U) == 127U : IN6_IS_ADDR_LOOPBACK(&v6) != 0;
  // Compared as it stands in the client's URL (no percent-decoding): URL-safe characters only.
  if (c.live.token.find_first_not_of("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
                                     "0123456789-._~") != std::string::npos) {
    r.out_of_range("live.token", "only letters, digits and - . _ ~ (it is sent in the URL)");
  }
  if (!loopback && c.live.token.empty()) {
    r.inconsistent("live.token", "the live view on " + c.live.address +
                                     " (not loopback) needs a token that clients present "
                                     "(docs/live.md)");
  }
}

void read_adapt(ConfigReader& r, AppConfig& c) {
  auto& a = c.adapt;
  a.test_motion.amplitude_m = r.number("adapt.test_motion.amplitude_m", {1e-4, 0.5}, 0.02);
  a.test_motion.max_speed_mps = r.number("adapt.test_motion.max_speed_mps", {1e-3, 2.0}, 0.1);
  a.test_motion.duration_s = r.number("adapt.test_motion.duration_s", {0.1, 60.0}, 3.0);
  a.settle_s = r.number("adapt.test_motion.settle_s", {0.0, 10.0}, 0.2);
  a.time_scale.iterations =
      static_cast<std::size_t>(r.integer("adapt.time_scale.iterations", 1, 20, 3));
  a.time_scale.min_frames =
      static_cast<std::size_t>(r.integer("adapt.time_scale.min_frames", 4, 100000, 30));
  a.time_scale.max_se_time_offset_s =
      r.number("adapt.time_scale.max_se_time_offset_s", kPositive, 3e-4);
  a.time_scale.max_se_scale_error =
      r.number("adapt.time_scale.max_se_scale_error", kPositive, 3e-4);
  a.time_scale.max_condition = r.number("adapt.time_scale.max_condition", {1.0, 1e12}, 100.0);
  auto& ad = a.adaptation;
  ad.online_rotation = r.boolean("adapt.rotation.online", true);
  ad.update_every_frames =
      static_cast<std::size_t>(r.integer("adapt.rotation.update_every_frames", 1, 10000, 5));
  // The fit needs the bends of the path inside its window: the window is a time, the
  // equations it holds follow from the loop period and the look-ahead.
  const double window_s = r.number("adapt.rotation.window_s", {0.05, 600.0}, 2.0);
  ad.rotation.window = static_cast<std::size_t>(
      std::ceil(window_s / (static_cast<double>(c.cycle.period.count()) * 1e-9 *
                            static_cast<double>(c.cycle.upper.stride))) *
      static_cast<double>(std::max<std::size_t>(c.cycle.upper.lookahead_steps, 1)));
  ad.rotation.stride = c.cycle.upper.stride;
  ad.rotation.time_offset_prior_s = r.number("adapt.rotation.time_offset_prior_s", kPositive, 0.02);
  ad.rotation.min_equations =
      static_cast<std::size_t>(r.integer("adapt.rotation.min_equations", 1, 1000000, 60));
  ad.rotation.min_baseline_m = r.number("adapt.rotation.min_baseline_m", kPositive, 0.02);
  ad.rotation.outlier_gate_rad = r.number("adapt.rotation.outlier_gate_rad", kPositive, 0.05);
  ad.rotation.max_se_rad = r.number("adapt.rotation.max_se_rad", kPositive, 2e-3);
  auto& ff = a.feedforward;
  ff.enabled = r.boolean("adapt.feedforward.enabled", false);
  ff.window_s = r.number("adapt.feedforward.window_s", {0.5, 600.0}, 8.0);
  ff.update_every_s = r.number("adapt.feedforward.update_every_s", {0.1, 600.0}, 2.0);
  ff.holdout_fraction = r.number("adapt.feedforward.holdout_fraction", {0.05, 0.95}, 0.25);
  ff.prior_weight = r.number("adapt.feedforward.prior_weight", {1e-9, 1e3}, 1e-3);
  ff.min_excitation_rad = r.number("adapt.feedforward.min_excitation_rad", {0.0, 1.0}, 2e-5);
  ff.max_step = r.number("adapt.feedforward.max_step", {1e-6, 100.0}, 0.5);
  ff.max_noise_gain = r.number("adapt.feedforward.max_noise_gain", {1.0, 1e4}, 30.0);
  ff.min_improvement = r.number("adapt.feedforward.min_improvement", {0.0, 0.99}, 0.05);
  ff.divergence_ratio = r.number("adapt.feedforward.divergence_ratio", {1.0, 100.0}, 1.2);
  ff.fault_scale_candidate =
      r.number("adapt.feedforward.fault_injection.scale_candidate", {0.0, 100.0}, 1.0);
  ff.fault_skip_improvement_check =
      r.boolean("adapt.feedforward.fault_injection.skip_improvement_check", false);
  auto& g = ad.guard;
  g.max_abs_time_offset_s = r.number("adapt.guard.max_abs_time_offset_s", {0.0, 1.0, true}, 0.05);
  g.max_abs_rotation_rad = r.number("adapt.guard.max_abs_rotation_rad", {0.0, 1.0, true}, 0.1);
  g.max_abs_scale_error = r.number("adapt.guard.max_abs_scale_error", {0.0, 1.0, true}, 0.05);
  g.max_rate_time_offset = r.number("adapt.guard.max_rate_time_offset", {0.0, 1.0, true}, 0.05);
  g.max_rate_rotation_rad_s =
      r.number("adapt.guard.max_rate_rotation_rad_s", {0.0, 1.0, true}, 0.05);
  g.max_rate_scale_per_s = r.number("adapt.guard.max_rate_scale_per_s", {0.0, 1.0, true}, 0.05);
  a.max_passes = static_cast<std::size_t>(r.integer("adapt.convergence.max_passes", 1, 100, 6));
  a.rotation_change_rad = r.number("adapt.convergence.rotation_change_rad", kPositive, 1e-4);

  c.evaluation.skip_s = r.number("evaluation.skip_s", {0.0, 100.0}, 0.1);
  {
    const std::string w = r.string("evaluation.window", std::string("cruise"));
    c.evaluation.whole_motion = w == "motion";
    if (w != "cruise" && w != "motion" && r.strict()) {
      r.out_of_range("evaluation.window", "'" + w + "' is not one of: cruise, motion");
    }
  }
}

}  // namespace

/// The whole schema, section by section in this order (later sections read earlier results).
AppConfig read_schema(ConfigReader& r) {
  AppConfig c;
  const double period_s = r.number("loop.period_s", {1e-4, 1.0});
  c.cycle.period = to_ns(period_s);
  c.sim.period = c.cycle.period;
  c.executive.period = c.cycle.period;
  c.executive.priority = static_cast<int>(r.integer("loop.priority", 0, 99, 80));
  c.executive.cpu = static_cast<int>(r.integer("loop.cpu", -1, 1023, -1));
  c.executive.lock_memory = r.boolean("loop.lock_memory", true);
  c.executive.prefault_stack_bytes =
      static_cast<std::size_t>(r.integer("loop.prefault_stack_bytes", 0, 4 << 20, 256 * 1024));
  const std::string policy = r.string("loop.overrun_policy", std::string("continue"));
  if (policy == "fault") {
    c.executive.overrun_policy = rt::OverrunPolicy::kFault;
  } else if (policy != "continue" && r.strict()) {
    r.out_of_range("loop.overrun_policy", "'" + policy + "' is not one of: continue, fault");
  }
  c.executive.max_consecutive_overruns =
      static_cast<std::uint32_t>(r.integer("loop.max_consecutive_overruns", 1, 1000000, 10));
  c.executive.stall_at_cycle = r.integer("loop.fault_injection.stall_at_cycle", -1, 1000000000, -1);

  c.state.dir = r.string("state.dir", std::string());
  c.state.load_calibration = r.boolean("state.load_calibration", false);
  c.state.save_calibration = r.boolean("state.save_calibration", true);
  c.state.recordings_budget_bytes = static_cast<std::uint64_t>(
      r.number("state.recordings_budget_mb", {1.0, 1e7}, 1024.0) * 1024.0 * 1024.0);

  read_live(r, c);
  read_robot(r, c);
  read_camera(r, c, period_s);
  read_cell(r, c);
  read_identify(r, c);  // before vision: time scaling's look-ahead needs the feedforward's taps
  read_vision(r, c, period_s);
  read_control(r, c);
  read_sim(r, c, period_s);
  read_adapt(r, c);
  return c;
}

}  // namespace linetrack::firmware
