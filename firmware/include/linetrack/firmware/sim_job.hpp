#pragma once
/// @file
/// The main job: the simulated cell closed by the cycle on a virtual clock, with evaluation
/// against the simulated truth; and the identification run of the feedforward.

#include <array>
#include <atomic>
#include <cstdint>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "linetrack/control/calibration.hpp"
#include "linetrack/drivers/rsi/rsi_robot.hpp"
#include "linetrack/drivers/trigger/pulse_tie.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {

class Recorder;

/// One cycle of a pass on the wall clock, for a figure (the --csv of the virtual clock is file
/// I/O the loop may not do): its truth and what the vision measured.
struct TracePoint {
  double t_s = 0.0;  ///< tick x period since the pass began
  double along_m = 0.0;
  double path_error_mm = 0.0;   ///< truth (the simulated cable)
  double pixel_error_px = 0.0;  ///< truth, middle row
  double measured_pixel_error_px = 0.0;
};

/// Written by the loop without allocating: sized before the run, one point per cycle until full.
struct PassTrace {
  std::vector<TracePoint> points;
  std::size_t count = 0;
};

struct RunOptions {
  std::optional<double> duration_s;  ///< default: the reference path plus 0.5 s
  std::string csv_file;              ///< empty: no CSV
  /// Calibration the loop starts with (nominal by default, or from `linetrack calibrate`).
  control::CalibrationParams initial;
  /// Adapt dalpha during the run in the adaptation thread.
  bool adapt_online = false;
  /// Record the run (`--record`); not owned.
  Recorder* recorder = nullptr;
  /// The cycles of a pass on the wall clock (run_realtime); not owned.
  PassTrace* trace = nullptr;
};

/// Percentiles of a timing histogram (microseconds).
struct TimingReport {
  double p50_us = 0.0;
  double p99_us = 0.0;
  double p999_us = 0.0;
  double max_us = 0.0;
};

/// A camera outside the simulated cell (camera.driver other than sim): its driver's counters.
struct CameraSummary {
  std::string driver;  ///< "aravis", "v4l2"
  std::string device;
  std::string description;  ///< what was negotiated (V4L2)
  drivers::CameraStats stats;
  std::int64_t device_offset_ns = 0;
  std::int64_t device_offset_spread_ns = 0;
  /// How the simulated cell was served: "gige" (Aravis' fake camera on loopback), "v4l2" (into a
  /// V4L2 output looped back to the capture device), "" (a real camera).
  std::string served;
  double lost_ratio_injected = 0.0;  ///< GigE: its share of GVSP packets not sent
  /// V4L2 output: slots the writer missed; GigE wired: exposures the readout fell behind on.
  std::uint64_t served_late = 0;
  /// GigE wired to the trigger line (sim.gige.gpio_sim_dir): rising edges its input saw.
  bool served_wired = false;
  std::uint64_t served_triggers = 0;
  std::uint64_t served_frames = 0;            ///< rendered and sent by the served camera
  std::uint64_t served_blank = 0;             ///< sent without the cell's image
  double served_trigger_delay_mean_us = 0.0;  ///< truth: slot's trigger instant to exposure
  double served_trigger_delay_max_us = 0.0;
  double served_readout_delay_mean_us = 0.0;  ///< GigE wired: exposure to its readout
  double served_readout_delay_max_us = 0.0;
  /// Evaluation of the served frames' tags: frames the loop took whose step (from the trigger
  /// stamp) is not the tick the camera was triggered in, and frames without a tag.
  std::uint64_t frames_misassociated = 0;
  std::uint64_t frames_untagged = 0;
  /// camera.triggered: how the frames were tied to the loop's trigger pulses.
  std::optional<drivers::PulseTieStats> pulse_tie;
};

/// How a run ended; set by whoever ended it. Every end brings the arm to rest within its limits
/// (a controlled stop: the loop holds at its last command and the setpoint limiter brakes), or,
/// for a robot fault, the robot interface stops the drives itself (CANopen: quick stop) while the
/// loop's command brakes as well.
enum class RunEnd : std::uint8_t {
  kCompleted,     ///< the reference path ended and the arm came to rest by itself
  kDuration,      ///< the run's duration (cycle count) ran out before: controlled stop
  kSignal,        ///< SIGINT/SIGTERM (the stop flag): controlled stop
  kVisionLost,    ///< no frame showed the line for too long: controlled stop
  kRobotFault,    ///< the robot interface reported kFault: the drives' quick stop
  kOverrunFault,  ///< the overrun policy (loop.overrun_policy: fault) faulted: controlled stop
  kDriverFault,   ///< another driver (the camera) reported a fatal error: controlled stop
};
/// The name in the summary (`end.reason`): "completed", "duration", ...
const char* to_string(RunEnd end) noexcept;
/// The ends that are faults (exit code 1, `fault` in the summary).
[[nodiscard]] constexpr bool is_fault(RunEnd end) noexcept {
  return end == RunEnd::kRobotFault || end == RunEnd::kOverrunFault || end == RunEnd::kDriverFault;
}

/// robot.interface: rsi: the driver's counters, its receive -> reply latency and the robot's
/// clock as the loop estimated it.
struct RsiSummary {
  std::string mode;  ///< absolute, relative
  drivers::rsi::RsiStats stats;
  double latency_p50_us = 0.0;
  double latency_p99_us = 0.0;
  double latency_p999_us = 0.0;
  double latency_max_us = 0.0;
  bool drift_known = false;
  double drift_ppm = 0.0;
  double jitter_mean_us = 0.0;
  double jitter_max_us = 0.0;
  std::uint64_t source_misses = 0;  ///< cycles the loop ran without the robot's packet
  std::string fault;
};

struct RunSummary {
  std::uint64_t cycles = 0;
  std::uint64_t cycles_evaluated = 0;
  double simulated_s = 0.0;
  double wall_s = 0.0;
  double realtime_factor = 0.0;
  /// From the plan's first moving step to the step it stood at the path's end (s); measured
  /// only where it ended (traverse_measured).
  double traverse_s = 0.0;
  bool traverse_measured = false;
  /// The plan's highest and mean speed along the path while moving (m/s).
  double max_plan_speed_mps = 0.0;
  double mean_plan_speed_mps = 0.0;
  double mean_path_error_mm = 0.0;
  double max_path_error_mm = 0.0;
  double rms_path_error_mm = 0.0;
  double mean_pixel_error_px = 0.0;
  double max_pixel_error_px = 0.0;
  /// Whether the figures above were measured: the truth exists only where the camera sees the
  /// simulated cell (its own camera, or the cell served through a real stack). A real camera's
  /// true errors are unknown: null in JSON, "not measured" in text.
  bool path_error_measured = false;
  bool pixel_error_measured = false;
  std::uint64_t frames = 0;
  /// Frames by their age when the loop took them, in steps (step - frame step): 0, 1, 2, >= 3.
  std::array<std::uint64_t, 4> frame_age_steps{};
  /// The longest run of cycles without a new frame while following the line (from the first
  /// frame on): how far the look-ahead of one frame had to carry the path.
  std::uint64_t max_frame_gap_cycles = 0;
  std::uint64_t rows_ok = 0;
  std::uint64_t rows_failed = 0;
  std::array<std::uint64_t, vision::kRowStatusCount> row_status{};
  std::uint64_t setpoints_limited = 0;
  std::uint64_t ik_failures = 0;
  drivers::sim::SimCellStats sim;
  /// camera.triggered: the trigger's counters (pulses, strobe edges associated, missing, extra).
  std::optional<drivers::TriggerStats> trigger;
  /// camera.triggered with the cell's own camera, evaluation: frames the loop used for a tick
  /// whose joint sample lies half a period or more from the instant the pulse that exposed them
  /// was planned for (minus the trigger's offset).
  std::uint64_t trigger_frames_misassociated = 0;
  /// Frames of pulses planned for a tick the loop has no joint sample of (a slot it skipped after
  /// an overrun, a robot packet that never came): not judged.
  std::uint64_t trigger_frames_not_judged = 0;
  bool feedforward = true;
  /// Calibration in use at the end of the run, and how often the adaptation published.
  control::CalibrationParams params;
  std::uint64_t params_published = 0;
  std::uint64_t records_dropped = 0;
  /// The rotation estimate at the end (online adaptation only).
  bool has_rotation = false;
  double rotation_se_rad = 0.0;
  std::size_t rotation_equations = 0;
  double rotation_time_offset_s = 0.0;  ///< the time offset the fit's bends point to
  double rotation_se_time_offset_s = 0.0;
  bool adapting = false;  ///< the calibration's adaptation ran
  /// The adaptive feedforward (adapt.feedforward.enabled): the model version in use at the end,
  /// publications this pass, whether its refit failed; with the virtual clock also its verdicts
  /// (cumulative since the session began) and this pass's windows (the tracking error).
  bool feedforward_adaptive = false;
  std::uint64_t feedforward_version = 0;
  std::uint64_t feedforward_published = 0;
  bool feedforward_failed = false;
  adapt::FeedforwardAdaptationStats feedforward_stats;
  std::vector<adapt::FeedforwardWindow> feedforward_windows;
  /// Wall-clock runs (`run --realtime`) only.
  bool realtime = false;
  bool rt_ok = false;       ///< SCHED_FIFO and mlockall succeeded
  bool preempt_rt = false;  ///< the kernel is PREEMPT_RT
  std::string rt_problems;  ///< what the RT set-up could not do
  TimingReport wakeup_latency;
  TimingReport compute;  ///< the cycle (vision + both control levels), sim drivers included
  std::uint64_t overruns = 0;
  std::uint64_t skipped_slots = 0;
  /// Clocked by the robot: cycles its packet did not come for (the loop ran them without).
  std::uint64_t cycles_without_robot = 0;
  /// An external robot: cycles it reported having held or moved on without the loop's setpoint
  /// (RSI: a late reply and the HOLDON rule; CANopen: the drives' missing-setpoint reaction).
  std::uint64_t robot_moved_on = 0;
  std::uint64_t timing_samples_dropped = 0;
  bool stopped_by_signal = false;
  /// No frame showed the line for longer than vision.max_missing_frames while tracking: the
  /// loop stopped the robot (controlled stop) at this step.
  bool vision_lost = false;
  std::int64_t vision_lost_step = -1;
  bool fault = false;  ///< the overrun policy or a robot or driver fault stopped the loop
  /// How the run ended (`end.reason`), the largest joint speed commanded in the last cycle,
  /// |q_cmd[k] - q_cmd[k-1]| / T (`end.last_command_speed_rad_s`), the tick of the cycle that
  /// began the end (-1: none), the cycles run after it until the loop ended (the controlled
  /// stop), and whether the command was at rest (unchanged for a few cycles) at the end.
  RunEnd end = RunEnd::kCompleted;
  double last_command_speed_rad_s = 0.0;
  std::int64_t end_tick = -1;
  std::uint64_t stop_cycles = 0;
  bool end_at_rest = false;
  /// The CANopen robot interface (robot.interface: canopen).
  std::optional<drivers::canopen::MasterStats> canopen;
  /// The RSI robot interface (robot.interface: rsi): the robot-clocked figures.
  std::optional<RsiSummary> rsi;
  std::string robot_fault;  ///< the robot interface's fault, by name
  std::optional<CameraSummary> camera;
};

/// The RSI part of the summary from the driver after the run (firmware/src/rsi_summary.cpp).
RsiSummary make_rsi_summary(const drivers::rsi::RsiRobot& robot, std::uint64_t cycles_without);
/// Prints the RSI part of the summary.
void print_rsi_text(std::ostream& os, const RsiSummary& r);
/// Runs the closed loop in simulation (one pass). Throws ConfigError for a bad feedforward file.
RunSummary run_sim(const AppConfig& config, const RunOptions& options);

void print_summary_text(std::ostream& os, const RunSummary& s);
/// One line per pass of `run --passes`: path error, the joints' tracking error (mean over the
/// joints of the RMS of measured - desired over the pass's adaptation windows, when the
/// feedforward adapts) and the feedforward model in use at the end.
void print_pass_line(std::ostream& os, std::size_t pass, const RunSummary& s);
void print_summary_json(std::ostream& os, const RunSummary& s);

struct IdentifyResult {
  control::FeedforwardModel model;
  /// RMS tracking error of the excitation run without and with the identified feedforward,
  /// replaying the same trajectory as desired positions (rad, all joints).
  double rms_error_plain_rad = 0.0;
  double rms_error_feedforward_rad = 0.0;
  /// The same per joint (the simulated cell's identification and validation only; NaN else).
  std::array<double, control::kJoints> joint_rms_plain_rad{};
  std::array<double, control::kJoints> joint_rms_feedforward_rad{};
  bool per_joint = false;
  /// Through an external robot (robot.interface canopen or rsi): what the RT session saw.
  bool external = false;
  std::int64_t cycles = 0;
  std::int64_t missing_samples = 0;  ///< cycles without a joint sample (left out of the fit)
  std::int64_t robot_moved_on = 0;   ///< the robot held or moved on (left out of the fit)
  std::int64_t limited_cycles = 0;   ///< the setpoint limiter changed the trajectory
  /// The validation steps (the middle 80 %) and those used: 0.5 s after a hold are left out
  /// (the arm's response to that, not to the model).
  std::size_t validation_steps = 0;
  std::size_t validation_kept_plain = 0;
  std::size_t validation_kept_feedforward = 0;
};

struct RobotLink;

/// The simulated cell's validation of @p model (no fit): the validation multisine of
/// `identify` tracked plain and with the model; the result's model is @p model.
IdentifyResult validate_feedforward(const AppConfig& c, const control::FeedforwardModel& model);

/// Excites every joint of the robot through its robot interface, identifies the
/// feedforward by least squares and validates it on a fresh trajectory.
/// With @p link's external robot (robot.interface canopen or rsi) the runs go through it in one
/// real-time session from where the arm stands (@p stop: a signal's flag, the arm brakes to
/// rest); else through a fresh simulated cell on the virtual clock. Throws TaskError when the
/// session ends early or the samples do not suffice.
IdentifyResult identify(const AppConfig& config, RobotLink* link = nullptr,
                        const std::atomic<bool>* stop = nullptr);

}  // namespace linetrack::firmware
