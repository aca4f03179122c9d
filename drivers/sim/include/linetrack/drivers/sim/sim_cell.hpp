#pragma once
/// @file
/// The simulated robot cell behind the real driver interfaces: a 6-axis arm with the
/// manufacturer's delaying joint control, encoders, a triggered camera rendering the cable, and
/// the truth (time offset, camera rotation, plane distance) that the controller never reads.

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <random>
#include <vector>

#include "linetrack/control/camera_module.hpp"
#include "linetrack/control/kinematics.hpp"
#include "linetrack/drivers/camera.hpp"
#include "linetrack/drivers/robot_interface.hpp"
#include "linetrack/drivers/sim/arm_dynamics.hpp"
#include "linetrack/drivers/sim/joint_dynamics.hpp"
#include "linetrack/drivers/sim/line_curve.hpp"
#include "linetrack/drivers/sim/line_renderer.hpp"
#include "linetrack/drivers/trigger/trigger.hpp"
#include "linetrack/vision/intrinsics.hpp"

namespace linetrack::drivers::sim {

/// How the simulated truth differs from the nominal calibration (paper sec. 2).
struct SimTruth {
  /// True exposure centre minus trigger stamp (s).
  double time_offset_s = 0.0;
  /// Rotation of the real camera about its optical axis relative to the nominal mount (rad).
  double optical_axis_rotation_rad = 0.0;
  /// Relative error of the nominal camera-to-plane distance (true = (1 + e) x nominal).
  double scale_error = 0.0;
};

struct SimCellConfig {
  std::chrono::nanoseconds period{20'000'000};
  std::uint64_t seed = 1;
  control::DhParameters dh;
  control::JointLimits limits;
  control::CameraMount mount;  ///< nominal mount; the truth adds the rotation error
  control::Pose work_frame = control::Pose::Identity();  ///< nominal work frame
  vision::Intrinsics intrinsics;
  std::vector<std::array<double, 2>> line_points;
  RenderConfig render;
  std::array<JointDynamicsConfig, control::kJoints> joints{};  ///< the linear arm's
  ArmModel arm_model = ArmModel::kLinear;
  MujocoArmConfig mujoco;  ///< the rigid-body arm's (arm_model kMujoco)
  std::size_t substeps = 20;
  double encoder_counts_per_rev = 1048576.0;
  double encoder_noise_rad = 1e-6;
  double exposure_s = 0.002;
  std::size_t motion_blur_samples = 1;
  std::size_t latency_steps = 1;
  /// The camera is triggered at every n-th tick (0, n, 2n, ...): its interval in loop cycles.
  std::size_t every_cycles = 1;
  SimTruth truth;
  /// Fault injection: the frames triggered at ticks [drop_frames_from, + drop_frames) never
  /// arrive (-1: none).
  std::int64_t drop_frames_from = -1;
  std::int64_t drop_frames = 0;
  /// Fault injection: from tick camera_fault_from on every take fails with a fatal driver error
  /// (DriverStatus::kFault), as a camera driver that gave up would report it (-1: never).
  std::int64_t camera_fault_from = -1;
  /// The joint controller's reaction to a cycle without a setpoint (the loop missed its slot):
  /// it continues the last setpoint with the last setpoint velocity for this many cycles in a
  /// row, then brakes to rest path-synchronously within the joints' acceleration limits. Never a
  /// hold of a moving target (an impossible stop). Like the CiA 402 drives' reaction
  /// (docs/target.md).
  std::size_t setpoint_loss_extrapolation = 2;
};

/// Counters of what the cell saw the controller do.
struct SimCellStats {
  std::uint64_t cycles = 0;
  std::uint64_t frames_dropped = 0;  ///< injected (SimCellConfig::drop_frames)
  /// With an external robot: frames not delivered because the drives' newest sample was older
  /// than the exposure by a period or more (the loop skipped slots): the cell cannot know the
  /// pose the camera saw.
  std::uint64_t frames_unknown_pose = 0;
  /// With a trigger (SimCell::set_trigger): frames exposed by its pulses, and pulses whose frame
  /// a newer one replaced before the loop took it.
  std::uint64_t frames_triggered = 0;
  std::uint64_t frames_overwritten = 0;
  std::uint64_t missing_setpoints = 0;
  /// Cycles of the joint controller's own missing-setpoint reaction (continued, braked): not
  /// judged as the loop's setpoints; the loop's next setpoint is judged from where they went.
  std::uint64_t extrapolated_setpoints = 0;
  std::uint64_t braked_setpoints = 0;
  std::uint64_t position_limit_violations = 0;
  std::uint64_t velocity_limit_violations = 0;
  std::uint64_t acceleration_limit_violations = 0;
  std::uint64_t rows_rendered = 0;
  /// Pixels rendered (the loop's search windows; a whole row where it searched the row).
  std::uint64_t pixels_rendered = 0;
};

class SimCell {
 public:
  SimCell(const SimCellConfig& config, const control::JointVector& initial_joints);
  ~SimCell();
  SimCell(const SimCell&) = delete;
  SimCell& operator=(const SimCell&) = delete;

  RobotInterface& robot() noexcept;
  Camera& camera() noexcept;

  /// Image and encoder noise from another seed from the next restart on (setup time).
  void reseed(std::uint64_t seed);
  /// Back to tick 0 at rest at @p q (no allocation).
  void restart(const control::JointVector& q) noexcept;
  /// Integrates one period with the setpoint of this cycle. RT-safe.
  void advance_rt() noexcept;

  /// Stamps the cell reports (joint samples, trigger stamps) are @p epoch plus the
  /// cell's own tick x period: on the wall clock, the executive's start on CLOCK_MONOTONIC.
  void set_epoch(std::chrono::nanoseconds epoch) noexcept {
    epoch_ = epoch;
    epoch_shared_.store(epoch.count(), std::memory_order_release);
  }
  [[nodiscard]] std::chrono::nanoseconds epoch() const noexcept { return epoch_; }
  /// The cell's time: the start of its current slot (epoch + tick x period). RT-safe.
  [[nodiscard]] std::chrono::nanoseconds cell_time() const noexcept {
    return epoch_ + tick_ * config_.period;
  }
  /// The camera is exposed by @p trigger's pulses (not owned; null, the default: on the
  /// cell's own grid, tick 0, n, 2n, ...). A frame per pulse, exposed at the pulse's exposure
  /// instant (its strobe edge when wired, else the pulse plus trigger.exposure_delay_s) plus the
  /// true time offset, delivered camera.latency_steps periods after the pulse and stamped with the
  /// exposure instant: what a hardware-triggered camera gives the loop. The caller starts the
  /// trigger. Setup time.
  void set_trigger(Trigger* trigger) noexcept { trigger_ = trigger; }
  /// An external robot (e.g. drives over CANopen) moves the arm: the cell integrates nothing and
  /// renders its images from the joint positions the robot reported (external_sample_rt), and
  /// checks the setpoints sent to it against the limits (external_setpoint_rt). Setup time.
  void set_external_robot(bool external) noexcept { external_ = external; }
  /// The robot's joint positions at @p stamp (on the epoch's clock). RT-safe.
  void external_sample_rt(std::chrono::nanoseconds stamp, const control::JointVector& q) noexcept;
  /// A setpoint sent to the external robot this cycle. RT-safe.
  void external_setpoint_rt(const control::JointVector& u) noexcept;
  /// The external robot's own setpoint generator is at @p q, velocity @p v: the next setpoint
  /// is checked from there when it @p moved_on without the loop (a missing-setpoint reaction)
  /// or a cycle went without a setpoint (it may have taken the last one late instead of
  /// holding). Otherwise the check stays on the loop's own setpoints. RT-safe.
  void external_resume_rt(const control::JointVector& q, const control::JointVector& v,
                          bool moved_on) noexcept;
  [[nodiscard]] std::int64_t tick() const noexcept { return tick_; }

  /// From now on the cell publishes where its true camera was over the last few periods, for a
  /// camera that exposes outside the loop's thread (setup time). The loop's own camera() then
  /// goes unused.
  void enable_exposure_feed();
  /// Camera thread (one consumer): the true camera poses over an exposure centred at @p centre
  /// (the cell's time: stamp - epoch) once the arm has moved past its end. kNoData: not yet;
  /// kFault: already older than the feed keeps. Wait-free.
  DriverStatus try_exposure(std::chrono::nanoseconds centre, ExposurePoses& out) noexcept;
  /// The stamp epoch (see set_epoch), readable from any thread.
  [[nodiscard]] std::chrono::nanoseconds epoch_any_thread() const noexcept {
    return std::chrono::nanoseconds(epoch_shared_.load(std::memory_order_acquire));
  }
  [[nodiscard]] const SimCellConfig& config() const noexcept { return config_; }

  // ---- Truth, for evaluation only ----
  [[nodiscard]] control::JointVector true_joints() const noexcept;
  [[nodiscard]] control::Pose true_tcp() const noexcept;
  /// TCP in the true work frame (x along the path, y lateral, z above the true plane).
  [[nodiscard]] control::Vec3 true_tcp_in_work() const noexcept;
  /// Distance in the work plane between the true TCP and the true cable (m, signed: + is +y).
  [[nodiscard]] double true_path_error_m() const noexcept;
  /// Column of the cable in the middle row of the frame taken this cycle minus the image
  /// centre (px), from the true exposure pose; NaN when no frame was taken this cycle.
  [[nodiscard]] double true_pixel_error_px() const noexcept;
  [[nodiscard]] const LineCurve& curve() const noexcept { return curve_; }
  [[nodiscard]] const SimCellStats& stats() const noexcept { return stats_; }
  /// The pulse whose frame the loop took last (triggered camera; tick -1 before the first).
  [[nodiscard]] const TriggerEvent& last_frame_pulse() const noexcept { return last_pulse_; }

 private:
  class Robot;
  class CameraImpl;
  struct ExposureFeed;
  struct Sample {
    std::chrono::nanoseconds stamp{0};
    control::JointVector q = control::JointVector::Zero();
  };
  [[nodiscard]] control::JointVector joints_at(std::chrono::nanoseconds t) const noexcept;
  [[nodiscard]] control::Pose camera_in_work_at(std::chrono::nanoseconds t) const noexcept;
  void take_frame_rt(std::uint64_t frame_id, std::chrono::nanoseconds centre) noexcept;
  /// The true exposure centre of the frame of @p tick on the cell's own grid (since the epoch,
  /// the true time offset included).
  [[nodiscard]] std::chrono::nanoseconds exposure_centre(std::int64_t tick) const noexcept;
  /// Whether the arm's history covers an exposure centred at @p centre (since the epoch): else
  /// the cell does not know the pose the camera saw. RT-safe.
  [[nodiscard]] bool exposure_known_rt(std::chrono::nanoseconds centre) const noexcept;
  void check_limits_rt(const control::JointVector& u) noexcept;
  /// The joint controller's reaction to a cycle without a setpoint (SimCellConfig).
  void setpoint_reaction_rt() noexcept;
  void exposure_at_rt(std::chrono::nanoseconds centre, ExposurePoses& out) const noexcept;
  /// The poses row @p row of the current frame was exposed at: the frame's, or with a rolling
  /// shutter (intrinsics.line_time_s) those of the row's own instant.
  const ExposurePoses& row_exposure_rt(int row) noexcept;
  void publish_exposures_rt() noexcept;
  std::chrono::nanoseconds published_until_{-1};

  SimCellConfig config_;
  control::ArmKinematics kinematics_;
  LineCurve curve_;
  LineRenderer renderer_;
  control::Pose flange_to_camera_true_;
  control::Pose base_to_true_work_;
  std::unique_ptr<ArmDynamics> arm_;
  std::mt19937_64 encoder_rng_;
  std::normal_distribution<double> encoder_noise_{0.0, 1.0};

  std::vector<Sample> history_;  // ring of substep states
  std::size_t history_head_ = 0;
  std::size_t history_size_ = 0;

  std::int64_t tick_ = 0;
  std::chrono::nanoseconds epoch_{0};
  bool external_ = false;
  control::JointVector encoder_ = control::JointVector::Zero();
  control::JointVector setpoint_ = control::JointVector::Zero();
  control::JointVector last_cmd_ = control::JointVector::Zero();
  control::JointVector last_cmd_velocity_ = control::JointVector::Zero();
  bool setpoint_this_cycle_ = false;
  bool missed_since_check_ = false;  // a cycle without a setpoint since the last one checked
  // The own joint controller's missing-setpoint reaction since the loop's last setpoint.
  std::size_t missing_in_row_ = 0;
  bool moved_on_ = false;       // reported to the loop at its next read, then cleared
  double moved_periods_ = 0.0;  // path advanced by the reaction, in periods of the last speed
  control::JointVector loss_velocity_ = control::JointVector::Zero();  // when the loss began
  double speed_fraction_ = 1.0;  // of loss_velocity_, while braking

  // Camera state: the current frame's exposure poses and lazily rendered rows.
  std::vector<std::uint8_t> image_;
  // Per row the columns [row_lo_, row_hi_) rendered so far for the current frame (empty: lo == hi).
  std::vector<int> row_lo_;
  std::vector<int> row_hi_;
  ExposurePoses exposure_;
  std::chrono::nanoseconds frame_centre_{0};  // the principal row's exposure centre
  ExposurePoses row_exposure_;                // a rolling shutter's row (row_exposure_rt)
  std::uint64_t frame_id_ = 0;
  std::int64_t frame_taken_tick_ = -1;
  std::int64_t last_frame_offered_ = -1;
  // Triggered camera (set_trigger): pulses taken from the trigger whose frames are not due yet.
  static constexpr std::size_t kPending = 16;
  Trigger* trigger_ = nullptr;
  std::array<TriggerEvent, kPending> pending_{};
  std::size_t pending_head_ = 0;
  std::size_t pending_count_ = 0;
  TriggerEvent last_pulse_;

  SimCellStats stats_;
  std::unique_ptr<Robot> robot_;
  std::unique_ptr<CameraImpl> camera_;
  std::unique_ptr<ExposureFeed> feed_;
  std::atomic<std::int64_t> epoch_shared_{0};
};

}  // namespace linetrack::drivers::sim
