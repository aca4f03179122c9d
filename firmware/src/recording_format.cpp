#include "recording_format.hpp"

#include <fstream>
#include <iterator>

namespace linetrack::firmware::detail {

namespace {
constexpr const char* kImageSchema =
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n"
    "================================================================================\n"
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

}  // namespace

// One channel per stream; the schema texts are the exact field order of the encoders below.
const std::array<Stream, 13> kStreams = {{
    {"/robot/joints", "linetrack_msgs/msg/JointSample",
     "int64 tick\nbool read\nuint8 status\nint64 stamp_ns\nfloat64[6] position\n"
     "bool has_demand\nbool drives_moved_on\nfloat64[6] demand_position\n"
     "float64[6] demand_velocity\nfloat64 moved_periods\n"},
    {"/camera/frame", "linetrack_msgs/msg/FrameTake",
     "int64 tick\nbool taken\nuint8 status\nuint64 frame_id\nint64 trigger_stamp_ns\n"
     "int32 width\nint32 height\nint16[] rows_read\nuint16 rows_not_noted\nbool pixels\n"},
    {"/camera/image", "sensor_msgs/msg/Image", kImageSchema},
    {"/loop/params", "linetrack_msgs/msg/CalibrationParams",
     "int64 tick\nuint64 version\nfloat64 time_offset_s\nfloat64 optical_axis_rotation_rad\n"
     "float64 scale_error\n"},
    {"/loop/events", "linetrack_msgs/msg/LoopEvent",
     "int64 tick\nuint8 kind  # 0 start, 1 hold, 2 robot held, 3 track\nint64 epoch_ns\n"
     "float64[6] q\n"},
    {"/robot/setpoint", "linetrack_msgs/msg/JointSetpoint",
     "int64 tick\nbool sent\nuint8 status\nint64 stamp_ns\nfloat64[6] position\n"},
    {"/loop/cycle", "linetrack_msgs/msg/CycleRecord",
     "int64 tick\nint64 stamp_ns\nuint8 robot_status\nfloat64[6] q_measured\n"
     "float64[6] q_desired\nfloat64[6] q_command\nuint8 motion\nuint32 run_id\nbool frame\n"
     "uint64 frame_id\nint64 frame_step\nint64 trigger_stamp_ns\nfloat64[] xi\nfloat64[] eta\n"
     "bool[] valid\nuint32 rows_ok\nuint32 rows_failed\nuint32[] row_status\n"
     "float64 measured_pixel_error_px\nbool limit_position\nbool limit_velocity\n"
     "bool limit_acceleration\nbool limit_non_finite\nbool ik_failed\nuint64 params_version\n"},
    {"/loop/timing", "linetrack_msgs/msg/CycleTiming", "int64 tick\nint64 compute_ns\n"},
    {"/recorder/stats", "linetrack_msgs/msg/RecorderStats",
     "int64 tick\nuint64 cycles_dropped\nuint64 frames_dropped\nuint64 frames_missing\n"},
    // The robot's own clock for each joint sample that has one (RSI: the IPOC), with the kernel
    // receive stamp and the mapping's drift: /robot/joints' stamp_ns is device_time mapped.
    {"/robot/clock", "linetrack_msgs/msg/DeviceClock",
     "int64 tick\nint64 device_time  # RSI: IPOC, ms\nint64 received_ns\nint64 stamp_ns\n"
     "float64 drift_ppm\n",
     /*since_version=*/3},
    // For a frame tied to a trigger pulse (camera.triggered): the loop tick of that pulse, which
    // the cycle takes as the frame's step.
    {"/camera/pulse", "linetrack_msgs/msg/FramePulse",
     "int64 tick\nint64 pulse_tick  # the loop tick of the pulse that exposed the frame\n",
     /*since_version=*/4},
    // The adaptive feedforward (adapt.feedforward.enabled): the model the loop takes from this
    // tick on, whenever its version changes (the first: the one it started with). The weights
    // per joint, future taps then past taps (control/feedforward.hpp).
    {"/loop/feedforward", "linetrack_msgs/msg/FeedforwardModel",
     "int64 tick\nuint64 version\nuint32 future_taps\nuint32 past_taps\n"
     "float64[] weights  # joint 1 future, joint 1 past, joint 2 future, ...\n",
     /*since_version=*/5},
    // With each /loop/feedforward message (same tick): the coupled model's cross weights
    // (identify.cross_taps; none for a model per joint). Joint 1's from joint 2 (C future,
    // then P past taps), from joint 3, ..., then joint 2's from joint 1, joint 3, ...
    {"/loop/feedforward_cross", "linetrack_msgs/msg/FeedforwardCoupling",
     "int64 tick\nuint64 version\nuint32 cross_taps\nuint32 past_taps\n"
     "float64[] weights  # joint 1 from joint 2 future, past, from joint 3, ..., joint 2 ...\n",
     /*since_version=*/7},
}};

const std::array<Stream, 3> kLiveStreams = {{
    // Every live.image_every-th frame, every live.image_scale-th row and column, rgb8: the rows
    // the loop read marked in red at both edges.
    {"/live/image", "sensor_msgs/msg/Image", kImageSchema},
    // The online adaptation's estimate of the camera's rotation about its optical axis (eq. 15)
    // at each update, accepted or not, with its robust standard error; the time offset the bends
    // point to (the joint fit's nuisance); the parameter set in use after it.
    {"/adapt/estimate", "linetrack_msgs/msg/AdaptEstimate",
     "int64 tick\nuint64 count\nfloat64 rotation_rad\nfloat64 rotation_se_rad\n"
     "float64 time_offset_s\nfloat64 time_offset_se_s\nuint64 equations\nuint64 rejected\n"
     "bool accepted\nuint64 params_version\nfloat64 params_time_offset_s\n"
     "float64 params_rotation_rad\nfloat64 params_scale_error\n"},
    // The simulated cell's truth: the tool's distance from the line (evaluation only), and
    // whether the cycle counts in the run summary's path error (evaluation.window).
    {"/sim/path_error", "linetrack_msgs/msg/PathError",
     "int64 tick\nfloat64 path_error_mm\nbool evaluated\n"},
}};

std::string read_text(const std::string& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    throw std::runtime_error(file + ": cannot read");
  }
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::vector<std::uint8_t> bytes_of(const std::string& s) { return {s.begin(), s.end()}; }

void put_vec(CdrWriter& w, const control::JointVector& q) {
  for (Eigen::Index j = 0; j < 6; ++j) {
    w.put<double>(q[j]);
  }
}

control::JointVector get_vec(CdrReader& r) {
  control::JointVector q;
  for (Eigen::Index j = 0; j < 6; ++j) {
    q[j] = r.get<double>();
  }
  return q;
}

drivers::DriverStatus status_of(CdrReader& r) {
  const auto s = r.get<std::uint8_t>();
  if (s > static_cast<std::uint8_t>(drivers::DriverStatus::kFault)) {
    r.fail("driver status " + std::to_string(s) + " unknown");
  }
  return static_cast<drivers::DriverStatus>(s);
}

void encode_cycle(CdrWriter& w, const rt::CycleRecord& c) {
  w.put<std::int64_t>(c.tick).put<std::int64_t>(c.stamp.count());
  w.put<std::uint8_t>(static_cast<std::uint8_t>(c.robot_status));
  put_vec(w, c.q_measured);
  put_vec(w, c.q_desired);
  put_vec(w, c.q_command);
  w.put<std::uint8_t>(static_cast<std::uint8_t>(c.motion)).put<std::uint32_t>(c.run_id);
  w.boolean(c.frame).put<std::uint64_t>(c.frame_id).put<std::int64_t>(c.frame_step);
  w.put<std::int64_t>(c.trigger_stamp.count());
  const std::size_t n = std::min(c.rows.count, c.rows.xi.size());
  w.sequence<double>(std::span<const double>(c.rows.xi.data(), n));
  w.sequence<double>(std::span<const double>(c.rows.eta.data(), n));
  w.put<std::uint32_t>(static_cast<std::uint32_t>(n));
  for (std::size_t i = 0; i < n; ++i) {
    w.boolean(c.rows.valid[i]);
  }
  w.put<std::uint32_t>(static_cast<std::uint32_t>(c.rows_ok));
  w.put<std::uint32_t>(static_cast<std::uint32_t>(c.rows_failed));
  w.sequence<std::uint32_t>(std::span<const std::uint32_t>(c.row_status));
  w.put<double>(c.measured_pixel_error_px);
  w.boolean(c.limits.position).boolean(c.limits.velocity).boolean(c.limits.acceleration);
  w.boolean(c.limits.non_finite).boolean(c.ik_failed).put<std::uint64_t>(c.params_version);
}

namespace {
constexpr std::size_t kRowStatusCountBeforeVersion6 = 5;
}  // namespace

rt::CycleRecord decode_cycle(CdrReader& r) {
  rt::CycleRecord c;
  c.tick = r.get<std::int64_t>();
  c.stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
  c.robot_status = status_of(r);
  c.q_measured = get_vec(r);
  c.q_desired = get_vec(r);
  c.q_command = get_vec(r);
  const auto motion = r.get<std::uint8_t>();
  if (motion > static_cast<std::uint8_t>(rt::Motion::kTestMotion)) {
    r.fail("motion " + std::to_string(motion) + " unknown");
  }
  c.motion = static_cast<rt::Motion>(motion);
  c.run_id = r.get<std::uint32_t>();
  c.frame = r.boolean();
  c.frame_id = r.get<std::uint64_t>();
  c.frame_step = r.get<std::int64_t>();
  c.trigger_stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
  const auto xi = r.sequence<double>(c.rows.xi.size());
  const auto eta = r.sequence<double>(c.rows.eta.size());
  const auto valid = r.get<std::uint32_t>();
  if (xi.size() != eta.size() || valid != xi.size()) {
    r.fail("xi, eta and valid differ in length");
  }
  c.rows.count = xi.size();
  for (std::size_t i = 0; i < xi.size(); ++i) {
    c.rows.xi[i] = xi[i];
    c.rows.eta[i] = eta[i];
    c.rows.valid[i] = r.boolean();
  }
  c.rows_ok = r.get<std::uint32_t>();
  c.rows_failed = r.get<std::uint32_t>();
  // Format version 6 added the statuses glint and second_line (at the end): an older file has
  // the first 5.
  const auto status = r.sequence<std::uint32_t>(c.row_status.size());
  if (status.size() != c.row_status.size() && status.size() != kRowStatusCountBeforeVersion6) {
    r.fail("row_status has " + std::to_string(status.size()) + " entries, expected " +
           std::to_string(c.row_status.size()));
  }
  std::copy(status.begin(), status.end(), c.row_status.begin());
  c.measured_pixel_error_px = r.get<double>();
  c.limits.position = r.boolean();
  c.limits.velocity = r.boolean();
  c.limits.acceleration = r.boolean();
  c.limits.non_finite = r.boolean();
  c.ik_failed = r.boolean();
  c.params_version = r.get<std::uint64_t>();
  return c;
}

}  // namespace linetrack::firmware::detail
