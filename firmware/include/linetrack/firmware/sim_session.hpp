#pragma once
/// @file
/// A simulated cell with the loop and, optionally, the adaptation thread: passes along the path,
/// the test motion of paper sec. 2.1, and the evaluation against the simulated truth.
///
/// On the virtual clock the session lets the adaptation thread take each cycle's record before
/// the next cycle runs (lockstep: simulated time stands still meanwhile). That models an
/// estimator that keeps up with the loop and makes runs deterministic; the cycle itself never
/// waits, and with lockstep off (or on the wall clock) nothing waits for the adaptation.

#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>

#include "linetrack/adapt/adaptation.hpp"
#include "linetrack/adapt/adaptation_thread.hpp"
#include "linetrack/adapt/time_scale_estimator.hpp"
#include "linetrack/drivers/tap.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/recording.hpp"
#include "linetrack/firmware/sim_job.hpp"
#include "linetrack/rt/executive.hpp"
#include "linetrack/rt/telemetry.hpp"

namespace linetrack::drivers {
class Trigger;
}  // namespace linetrack::drivers

namespace linetrack::firmware {

class ServiceNotifier;

struct CameraRig;

/// `--require-rt` and the loop thread could not get real-time scheduling (exit code 3).
class RtUnavailableError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct RealtimeOptions {
  rt::ExecutiveConfig executive;
  bool require_rt = false;
  /// The robot clocks the loop (robot.interface: rsi): not owned; null: the executive's grid.
  drivers::CycleSource* cycle_source = nullptr;
  /// Tests: called in the loop thread right before (true) and after (false) each cycle.
  void (*cycle_hook)(bool begin) = nullptr;
  /// Called in the calling thread as soon as the loop's thread has ended, before anything else
  /// (e.g. parking the robot link, so the robot gets its replies again at once). Not RT.
  std::function<void()> after_loop;
  /// Under systemd: READY once the loop runs, the watchdog fed while it makes progress
  /// (service.hpp). Not owned; null: the calling thread simply waits for the loop.
  const ServiceNotifier* service = nullptr;
};

/// The task cannot be carried out as asked (e.g. the line is not visible for the test motion).
class TaskError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CalibrationResult {
  adapt::TimeScaleEstimate estimate;
  control::Vec3 direction = control::Vec3::Zero();  ///< of the test motion (base frame)
  drivers::sim::SimTruth truth;                     ///< for reporting only
  /// Through an external robot (calibrate_realtime): the cycles and the limit violations of
  /// the loop's setpoints as the cell judged them.
  bool external = false;
  std::int64_t cycles = 0;
  std::uint64_t limit_violations = 0;
};

class SimSession {
 public:
  /// @p initial: the parameters the loop starts with. @p online: run the adaptation thread
  /// (dalpha during tracking). @p lockstep: see the file comment.
  /// @p external_robot (optional, not owned): the loop drives it instead of the simulated arm
  /// (e.g. the CANopen master); the cell then renders from the positions it reports.
  SimSession(const AppConfig& config, const control::CalibrationParams& initial, bool online,
             bool lockstep = true, drivers::RobotInterface* external_robot = nullptr);
  ~SimSession();
  SimSession(const SimSession&) = delete;
  SimSession& operator=(const SimSession&) = delete;

  /// Noise of the simulated images and encoders from @p seed on (held-out evaluation).
  void reseed(std::uint64_t seed) { cell_.reseed(seed); }
  /// One pass along the path from the start pose; adaptation state carries over between passes.
  RunSummary run_pass(const RunOptions& options);
  /// One pass on the wall clock: the loop in its own thread under the RT executive (SCHED_FIFO,
  /// mlockall, absolute sleeps), timing to the telemetry thread. When @p stop becomes true the
  /// loop brings the robot to a controlled stop, then returns. Construct the session with
  /// lockstep = false: nothing may wait for the adaptation here.
  /// Throws RtUnavailableError with require_rt when real-time scheduling is not available.
  RunSummary run_realtime(const RunOptions& options, const RealtimeOptions& rt_options,
                          const std::atomic<bool>* stop);
  /// The test motion at the start pose and the estimate of dk and dm (paper sec. 2.1).
  /// Throws TaskError when the line is not visible in the middle row.
  CalibrationResult calibrate();
  /// The same through the external robot on the RT executive (clocked by @p rt_options'
  /// cycle source, if any): the cell's camera renders from the joints the robot reports. On
  /// @p stop, a fault or an overrun fault the arm is brought to rest and TaskError thrown.
  CalibrationResult calibrate_realtime(const RealtimeOptions& rt_options,
                                       const std::atomic<bool>* stop);

  /// The cycles a pass runs before its end begins (the path plus 0.5 s, or options.duration_s).
  [[nodiscard]] std::int64_t pass_cycles(const RunOptions& options) const;
  /// The longest a pass's end (a controlled stop) can last, in cycles.
  [[nodiscard]] std::int64_t stop_cycles() const;

  /// The parameter set the loop would use now.
  [[nodiscard]] control::CalibrationParams params();
  /// The rotation estimator's state (only with online adaptation; read while the thread idles).
  [[nodiscard]] std::optional<adapt::RotationEstimate> rotation() const;
  /// The adaptation thread (null without online adaptation); it starts with the first pass.
  [[nodiscard]] adapt::AdaptationThread* thread() noexcept { return thread_.get(); }
  /// The feedforward model the cycle uses now (the adapted one, with adapt.feedforward).
  [[nodiscard]] const control::FeedforwardModel& cycle_feedforward() const noexcept {
    return cycle_.feedforward();
  }

 private:
  friend class RealtimeBody;
  friend class CalibrateBody;
  /// Accumulators of one pass.
  struct PassState {
    RunSummary summary;
    control::CalibrationParams params;
    double path_mm = 0.0;   ///< truth of the last cycle
    double pixel_px = 0.0;  ///< truth of the last cycle
    double sum_path = 0.0;
    double sum_path2 = 0.0;
    double sum_pixel = 0.0;
    std::uint64_t n_pixel = 0;
    std::uint64_t published_before = 0;
    std::uint64_t feedforward_published_before = 0;
    std::size_t feedforward_windows_before = 0;
    std::uint64_t dropped_before = 0;
    std::uint64_t misassociated = 0;
    std::uint64_t untagged = 0;
    /// The cell's triggered frames whose pulse was planned for another instant than the joint
    /// sample of the loop tick the frame was used for (more than half a period apart).
    std::uint64_t trigger_misassociated = 0;
    std::uint64_t trigger_not_judged = 0;  ///< their tick has no joint sample (skipped, no packet)
    /// The joint sample stamp of each of the last kTickStamps loop ticks (by tick), for that.
    struct TickStamp {
      std::int64_t tick = -1;
      std::chrono::nanoseconds stamp{0};
    };
    static constexpr std::size_t kTickStamps = 64;
    std::array<TickStamp, kTickStamps> tick_stamps{};
    std::int64_t last_frame_cycle = -1;  ///< cycle of the last frame taken while tracking
    std::chrono::nanoseconds skip{0};
    double sum_plan_speed = 0.0;
    std::uint64_t n_plan_speed = 0;
    std::int64_t last_step = -1;
    bool stopping = false;  ///< the end of the run is under way (summary.end says why)
    std::int64_t stop_deadline = 0;
    std::int64_t stop_earliest = 0;  ///< the stop does not end before this tick
    std::int64_t still = 0;          ///< cycles in a row the command did not change
    std::int64_t step = 0;           ///< of the last cycle
    double last_speed_rad_s = 0.0;   ///< largest joint speed commanded in the last cycle
    bool robot_fault = false;        ///< the robot interface reported kFault
    bool driver_fault = false;       ///< the camera driver reported kFault
    control::JointVector last_command = control::JointVector::Zero();
  };
  void begin_pass(PassState& st, Recorder* recorder);
  /// camera.triggered: (re)starts the trigger on the grid from @p origin (every
  /// camera.every_cycles slots), its clock the wall's or the cell's. Not RT.
  void start_trigger(std::chrono::nanoseconds origin, bool wall);
  /// Notes what the session tells the cycle besides step_rt, for the recording. RT-safe.
  void note_event_rt(LoopEventKind kind, const control::JointVector& q,
                     std::chrono::nanoseconds epoch = std::chrono::nanoseconds(0)) noexcept;
  /// Slots the executive skipped before tick @p tick (an overrun, robot packets the loop found
  /// stale): the cell advances through them, the cycle pauses its plan by them. @p robot_silent:
  /// this cycle runs without the robot's packet (Executive::source_event_missing): the plan
  /// pauses by it too (Cycle::robot_silent_rt). Both noted for the recording. RT-safe.
  void skip_to_rt(std::int64_t tick, bool robot_silent = false) noexcept;
  /// One cycle of the loop on the simulated cell, with evaluation. RT-safe (allocation-free).
  rt::CycleRecord step_once(std::int64_t k, PassState& st) noexcept;
  /// Begins the end of the run for @p why after (or, from the executive's stop request,
  /// before) the cycle of tick @p k: a controlled stop where the last command was. RT-safe.
  void begin_stop_rt(PassState& st, std::int64_t k, RunEnd why) noexcept;
  /// The plan's first moving step (max() before it moves) and the step it stands at the path's
  /// end (max() before), with time scaling the plan's, else the reference's.
  [[nodiscard]] std::int64_t moving_from_step() const noexcept;
  [[nodiscard]] std::int64_t ended_step() const noexcept;
  /// The pass's end: the recorder no longer reads this session's estimates.
  void release_recorder();
  /// Whether step @p step's path error counts (evaluation.window).
  [[nodiscard]] bool in_evaluation_rt(std::int64_t step, const PassState& st) const noexcept;
  /// The run's cycles ran out with the cycle of tick @p k: the end is "completed" when the
  /// path had ended and the arm stood still by itself, else "duration". RT-safe.
  void end_of_cycles_rt(PassState& st, std::int64_t k) noexcept;
  /// The end under way is over: the command at rest, or the stop's deadline. RT-safe.
  [[nodiscard]] static bool stop_done_rt(const PassState& st, std::int64_t k) noexcept;
  void finish_pass(PassState& st, double wall_s);
  void push_record(const rt::CycleRecord& record) noexcept;
  control::JointVector read_start();
  /// The camera the loop reads: the cell's own, or the external one (camera.driver).
  drivers::Camera& loop_camera() noexcept;
  void require_own_camera(const char* what) const;
  /// Fills summary.camera from the external camera's counters.
  void camera_summary(RunSummary& summary, const PassState& st) const;

  /// The external robot as the cycle reads it: each joint sample reaches the cell at once, so
  /// the frame taken in the same cycle renders from it, as the cell's own arm's history would.
  class ArmFeed final : public drivers::RobotInterface {
   public:
    ArmFeed(drivers::RobotInterface* inner, drivers::sim::SimCell& cell) noexcept
        : inner_(inner), cell_(cell) {}
    drivers::DriverStatus read_joints_rt(drivers::JointSample& sample) noexcept override;
    drivers::DriverStatus send_setpoint_rt(
        const drivers::JointSetpoint& setpoint) noexcept override {
      return inner_->send_setpoint_rt(setpoint);
    }

   private:
    drivers::RobotInterface* inner_;
    drivers::sim::SimCell& cell_;
  };

  AppConfig config_;
  rt::CycleSetup setup_;
  control::JointVector q0_;
  drivers::sim::SimCell cell_;
  ArmFeed arm_feed_;
  std::unique_ptr<CameraRig> cameras_;  // camera.driver other than sim
  // camera.triggered: the cell's camera exposed by these pulses; the simulated trigger reads
  // the cell's time on the virtual clock, CLOCK_MONOTONIC on the wall clock.
  class TriggerClock;
  std::unique_ptr<TriggerClock> trigger_clock_;
  std::unique_ptr<drivers::Trigger> trigger_;
  // The trigger grid's slot 0 (start_trigger).
  std::chrono::nanoseconds trigger_origin_{0};
  /// Tells the camera tap the trigger's slot of the loop's tick 0, once the loop's epoch is
  /// known (@p robot_grid: the pulses follow the robot's grid, whose slot 0 is the loop's).
  /// RT-safe.
  void set_trigger_slot_base_rt(bool robot_grid, std::chrono::nanoseconds epoch) noexcept;
  // The cycle talks to the cell through the recording taps (pass-through unless recording).
  drivers::CycleIo io_;
  drivers::RobotTap robot_tap_;
  drivers::CameraTap camera_tap_;
  rt::Cycle cycle_;
  Recorder* recorder_ = nullptr;
  RecordedCycle pending_;
  drivers::RobotInterface* external_robot_ = nullptr;
  control::JointVector start_q_ = control::JointVector::Zero();
  control::CalibrationParams fixed_;
  bool lockstep_;
  std::unique_ptr<adapt::Adaptation> adaptation_;
  std::unique_ptr<adapt::AdaptationThread> thread_;
  std::unique_ptr<adapt::FeedforwardAdaptation> feedforward_;
  bool calibration_online_ = false;
  std::uint64_t recorded_feedforward_version_ = 0;  ///< the identified model's
  std::uint64_t pushed_ = 0;
  std::uint64_t dropped_ = 0;
};

}  // namespace linetrack::firmware
