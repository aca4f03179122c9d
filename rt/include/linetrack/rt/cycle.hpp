#pragma once
/// @file
/// One step of the closed loop, as a single RT-safe function: read encoders -> camera pose ->
/// vision -> upper level -> feedforward -> limited setpoint. Everything it needs is allocated
/// in the constructor; step_rt() performs no heap allocation, takes no locks, does not log and
/// does not throw. The executive (rt/) and the simulated job both call it once per period.

#include <array>
#include <chrono>
#include <cstdint>

#include "linetrack/control/calibration.hpp"
#include "linetrack/control/camera_module.hpp"
#include "linetrack/control/feedforward.hpp"
#include "linetrack/control/kinematics.hpp"
#include "linetrack/control/reference_path.hpp"
#include "linetrack/control/setpoint_limiter.hpp"
#include "linetrack/control/speed_plan.hpp"
#include "linetrack/control/test_motion.hpp"
#include "linetrack/control/upper_level.hpp"
#include "linetrack/drivers/camera.hpp"
#include "linetrack/drivers/robot_interface.hpp"
#include "linetrack/vision/intrinsics.hpp"
#include "linetrack/vision/line_extractor.hpp"

namespace linetrack::rt {

/// Everything the cycle is built from (nominal calibration only; never the truth).
struct CycleSetup {
  std::chrono::nanoseconds period{20'000'000};
  control::DhParameters dh;
  control::JointLimits limits;
  control::CameraMount mount;
  control::ReferencePathConfig reference;
  /// Time scaling (cell.reference.time_scaling): the steps follow a plan made online from the
  /// seen line (control/speed_plan.hpp) instead of the reference's fixed speed profile. Its
  /// commit_steps is the cycle's (the feedforward's horizon + 1).
  bool time_scaling = false;
  control::SpeedPlanConfig speed_plan;
  vision::Intrinsics intrinsics;
  vision::ExtractorConfig extractor;
  control::UpperLevelConfig upper;
  control::FeedforwardModel feedforward;
  /// false: the desired joint positions are sent as they are (no lower level).
  bool feedforward_enabled = true;
  /// Fraction of the joint limits kept in reserve by the setpoint limiter (encoder noise and
  /// quantisation make the measured start differ slightly from the robot's own setpoint).
  double limit_margin = 0.02;
  /// Frames (camera intervals of upper.stride steps) of tracking without a frame that showed
  /// the line (at least one row measured) after which the cycle reports the vision lost
  /// (CycleRecord::vision_lost): up to then the look-ahead points of the last good frame carry the
  /// path, after it the caller stops.
  std::size_t max_missing_frames = 5;
  /// The same before the first frame that showed the line since tracking (re)started: a camera
  /// needs a few triggers to deliver, and the arm stands still for the reference's start delay.
  std::size_t max_missing_first_frames = 10;
  /// A frame's step from its trigger stamp against the newest joint sample's stamp and step
  /// (the robot's clock: a trigger that follows the robot's grid, camera.triggered through RSI)
  /// instead of on the run's nominal grid (epoch + step x period), which a robot clock that
  /// drifts against CLOCK_MONOTONIC leaves by half a cycle within seconds to minutes.
  bool frame_step_from_samples = false;
};

/// The time-scaling plan's configuration for @p setup (the reference's path, speed and ramps,
/// the feedforward's horizon).
control::SpeedPlanConfig plan_config(const CycleSetup& setup) noexcept;

/// The limits the cycle commands within: @p limits shrunk by @p margin.
control::JointLimits commanded_limits(const control::JointLimits& limits, double margin) noexcept;

/// The drivers the cycle talks to.
struct CycleDrivers {
  drivers::RobotInterface& robot;
  drivers::Camera& camera;
};

/// Where the desired trajectory comes from.
enum class Motion : std::uint8_t {
  kTrack,       ///< follow the line: the upper level (paper sec. 1)
  kHold,        ///< stand still at the pose given to hold_rt()
  kTestMotion,  ///< the test motion of paper sec. 2.1 around the held pose
};

/// What one cycle did; plain data for telemetry, CSV, evaluation and the adaptation.
/// Copies never throw (fixed-size members only), which the lock-free ring requires.
struct CycleRecord {
  CycleRecord() noexcept = default;
  CycleRecord(const CycleRecord&) noexcept = default;
  CycleRecord& operator=(const CycleRecord&) noexcept = default;
  ~CycleRecord() = default;

  std::int64_t tick = 0;
  /// Step of the plan this cycle ran: the tick minus the slots the robot held (see
  /// Cycle::robot_held_rt). Equal to the tick in a run without overruns.
  std::int64_t step = 0;
  std::chrono::nanoseconds stamp{0};
  drivers::DriverStatus robot_status = drivers::DriverStatus::kOk;
  control::JointVector q_measured = control::JointVector::Zero();
  control::JointVector q_desired = control::JointVector::Zero();
  control::JointVector q_command = control::JointVector::Zero();
  Motion motion = Motion::kTrack;
  /// Increases with every start_rt(): records of different runs never pair.
  std::uint32_t run_id = 0;
  bool frame = false;
  std::uint64_t frame_id = 0;
  /// Step of the frame (its trigger stamp in periods) and the stamp itself.
  std::int64_t frame_step = 0;
  std::chrono::nanoseconds trigger_stamp{0};
  /// Raw image measurements of the frame: xi from the image, eta of the row read (not corrected
  /// by the calibration parameters), one per look-ahead step.
  control::LookaheadRows rows;
  std::size_t rows_ok = 0;
  std::size_t rows_failed = 0;
  std::array<std::uint32_t, vision::kRowStatusCount> row_status{};
  /// Measured line column in the middle row minus the image centre (px); NaN if not measured.
  double measured_pixel_error_px = 0.0;
  control::LimitReport limits;
  bool ik_failed = false;
  /// Tracking and no frame showed the line for more than CycleSetup::max_missing_frames steps.
  bool vision_lost = false;
  /// Version of the calibration parameter set used this cycle.
  std::uint64_t params_version = 0;
};

/// The stages of step_rt, for a benchmark to see where the compute time goes.
enum class Stage : std::uint8_t {
  kJoints,        ///< read the joints, the pose history, the step bookkeeping
  kCameraModule,  ///< the camera pose at the frame's trigger stamp (eq. 3, from the history)
  kUpperLevel,    ///< the rows to read (eq. 8), the line points' update, the desired poses
  kVision,        ///< row-wise line extraction
  kKinematics,    ///< inverse kinematics of the desired poses over the horizon
  kFeedforward,   ///< the feedforward filter (eq. 11)
  kLimiter,       ///< the setpoint limiter and the send
};
inline constexpr std::size_t kStageCount = 7;
/// Nanoseconds per stage of the last step_rt (steady clock).
struct StageTimes {
  std::array<std::int64_t, kStageCount> ns{};
};

class Cycle {
 public:
  Cycle(const CycleSetup& setup, CycleDrivers drivers);

  /// Benchmarks: times the stages of every step_rt into @p times (nullptr, the default: off;
  /// on, it reads the steady clock at every stage boundary, about 40 times a step).
  void time_stages(StageTimes* times) noexcept { stage_times_ = times; }

  /// Prepares a run from rest at the measured joints @p q; @p epoch is the stamp of step 0 on
  /// the drivers' clock (frames are assigned to steps relative to it). No allocation.
  void start_rt(const control::JointVector& q,
                std::chrono::nanoseconds epoch = std::chrono::nanoseconds(0)) noexcept;
  /// The robot held its last setpoint for @p skipped_slots missed slots (overrun): the limiter
  /// restarts from rest there, and the plan resumes where it stopped instead of jumping ahead
  /// by the missed steps (its epoch moves by the held time). Applied at the next step: a robot
  /// that reports its own setpoint state (JointSample::has_demand) is continued from that
  /// state instead of rest, and the plan moves only by the slots it did not advance along its
  /// path (JointSample::moved_periods). RT-safe.
  void robot_held_rt(std::int64_t skipped_slots) noexcept;
  /// The robot sent nothing for this step (a clock master's packet that did not come: RSI):
  /// it cannot take this step's setpoint in time and holds where it was (its rule for a
  /// missing reply). The plan pauses by this step (its epoch moves by a period), so that it
  /// neither runs ahead of the held robot nor counts the step against the vision
  /// (CycleRecord::vision_lost: frames need the robot's report of where it was). The limiter
  /// goes on from its own state: what the cycle computes now reaches the robot only as a late
  /// answer it may still take, and must be within the limits from what it took last. When the
  /// robot reports again its own setpoint state is continued from (JointSample::drives_moved_on).
  /// Call before the step. RT-safe.
  void robot_silent_rt() noexcept { ++silent_slots_; }

  /// Stand still at the flange pose of joints @p q (e.g. before the test motion). RT-safe.
  void hold_rt(const control::JointVector& q) noexcept;
  /// Runs @p motion around the held pose from step @p start_tick on; @p motion must outlive it.
  void start_test_motion_rt(const control::TestMotion& motion, std::int64_t start_tick) noexcept;
  /// Back to following the line. RT-safe.
  void track_rt() noexcept {
    motion_ = Motion::kTrack;
    vision_restart_ = true;
  }
  [[nodiscard]] Motion motion() const noexcept { return motion_; }

  /// The adaptive feedforward's newest model (read from its double buffer each cycle): taken
  /// for the following steps when its version differs from the one in use. RT-safe (a copy of
  /// a fixed-size struct).
  void use_feedforward_rt(const control::FeedforwardModel& model) noexcept {
    if (model.version != setup_.feedforward.version) {
      setup_.feedforward = model;
    }
  }
  [[nodiscard]] std::uint64_t feedforward_version() const noexcept {
    return setup_.feedforward.version;
  }
  [[nodiscard]] const control::FeedforwardModel& feedforward() const noexcept {
    return setup_.feedforward;
  }

  /// Runs step @p tick. RT-safe: no allocation, no locks, no logging, no exceptions.
  CycleRecord step_rt(std::int64_t tick, const control::CalibrationParams& params) noexcept;

  [[nodiscard]] const control::ArmKinematics& kinematics() const noexcept { return kinematics_; }
  [[nodiscard]] const control::ReferencePath& reference() const noexcept { return reference_; }
  [[nodiscard]] const control::UpperLevel& upper_level() const noexcept { return upper_; }
  /// The plan the steps follow with time scaling (unused without).
  [[nodiscard]] const control::SpeedPlan& speed_plan() const noexcept { return plan_; }
  [[nodiscard]] const control::CameraModule& camera_module() const noexcept {
    return camera_module_;
  }
  [[nodiscard]] const CycleSetup& setup() const noexcept { return setup_; }

 private:
  /// With a rolling shutter: the camera's pose when image row @p row of the frame was exposed.
  bool pose_at_row_rt(const drivers::FrameInfo& info, double row,
                      const control::CalibrationParams& params,
                      control::Pose& camera) const noexcept;
  /// With a rolling shutter: each planned row re-projected from the pose of its own instant.
  void plan_rows_at_their_instants_rt(const drivers::FrameInfo& info,
                                      const control::CalibrationParams& params,
                                      const control::Pose& camera) noexcept;
  void measure_frame_rt(const drivers::FrameInfo& info, const control::CalibrationParams& params,
                        CycleRecord& record) noexcept;
  [[nodiscard]] std::size_t horizon() const noexcept;
  [[nodiscard]] control::Pose desired_flange_rt(std::int64_t step) const noexcept;
  /// The time since the last mark goes to @p stage (when timing stages).
  void mark(Stage stage) noexcept {
    if (stage_times_ != nullptr) {
      const auto now = std::chrono::steady_clock::now();
      stage_times_->ns[static_cast<std::size_t>(stage)] += (now - stage_mark_).count();
      stage_mark_ = now;
    }
  }

  CycleSetup setup_;
  CycleDrivers drivers_;
  control::ArmKinematics kinematics_;
  control::ReferencePath reference_;
  control::SpeedPlan plan_;
  control::SpeedEnvelope envelope_;
  control::CameraModule camera_module_;
  control::UpperLevel upper_;
  vision::LineExtractor extractor_;
  // After a miss in its window a row is searched again over kRetryWidening times the window:
  // the prediction may be off after a jump, but not by the whole row. Searched whole, a row over
  // a cover found the crossing cable 150 mm aside as the line (sim-paper: 33 mm path error).
  static constexpr int kRetryWidening = 4;
  vision::LineExtractor retry_extractor_;
  control::JointLimits limits_;
  control::SetpointLimiter limiter_;
  control::PoseHistory history_;
  control::DesiredWindow window_;
  control::LookaheadRows rows_;
  std::array<control::JointVector, control::kMaxPastTaps> past_desired_{};
  std::array<double, control::kMaxLookahead + 1> last_column_{};
  double width_reference_ = 0.0;  ///< the last clean tracking frame's median run width (gate)
  double period_s_;
  std::chrono::nanoseconds epoch_{0};
  /// The newest joint sample of this run (frame_step_from_samples): its stamp and step.
  bool have_sample_ = false;
  std::chrono::nanoseconds sample_stamp_{0};
  std::int64_t sample_step_ = 0;
  /// Ticks minus plan steps: the slots the robot held in this run.
  std::int64_t step_offset_ = 0;
  /// Step of the last frame that showed the line; restarted when tracking (re)starts.
  std::int64_t last_vision_step_ = 0;
  bool vision_restart_ = true;
  bool vision_seen_ = false;       // a frame showed the line since tracking (re)started
  bool robot_held_ = false;        // robot_held_rt since the last step
  std::int64_t held_slots_ = 0;    // the slots it reported
  std::int64_t silent_slots_ = 0;  // robot_silent_rt since the last step
  std::uint32_t run_id_ = 0;
  Motion motion_ = Motion::kTrack;
  control::Pose hold_flange_ = control::Pose::Identity();
  const control::TestMotion* test_motion_ = nullptr;
  std::int64_t test_motion_start_ = 0;
  StageTimes* stage_times_ = nullptr;
  std::chrono::steady_clock::time_point stage_mark_{};
};

}  // namespace linetrack::rt
