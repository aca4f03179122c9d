#pragma once
/// @file
/// The cell configuration: one YAML file per cell setup (config/*.yaml), SI units, validated as
/// a whole before anything starts. docs/config.md documents every key and its default.

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "linetrack/adapt/adaptation.hpp"
#include "linetrack/adapt/feedforward_adaptation.hpp"
#include "linetrack/adapt/time_scale_estimator.hpp"
#include "linetrack/control/feedforward.hpp"
#include "linetrack/control/test_motion.hpp"
#include "linetrack/drivers/camera/aravis_camera.hpp"
#include "linetrack/drivers/camera/v4l2_camera.hpp"
#include "linetrack/drivers/canopen/cia402_master.hpp"
#include "linetrack/drivers/rsi/rsi_robot.hpp"
#include "linetrack/drivers/sim/gige_sim_camera.hpp"
#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/drivers/sim/v4l2_sim_output.hpp"
#include "linetrack/drivers/trigger/gpiod_trigger.hpp"
#include "linetrack/drivers/trigger/sim_trigger.hpp"
#include "linetrack/firmware/config_reader.hpp"
#include "linetrack/firmware/live_server.hpp"
#include "linetrack/rt/cycle.hpp"
#include "linetrack/rt/executive.hpp"

namespace linetrack::firmware {

/// The excitation run of `linetrack identify`.
struct IdentifyConfig {
  double duration_s = 30.0;
  double amplitude_rad = 0.02;
  double min_frequency_hz = 0.2;
  double max_frequency_hz = 6.0;
  std::size_t future_taps = 6;
  std::size_t past_taps = 2;
  /// 0: a model per joint; C > 0: the coupled model (control/feedforward.hpp).
  std::size_t cross_taps = 0;
  /// identify --from-recording: the pull toward control.feedforward_file's model.
  double prior_weight = 1e-3;
  double ridge = 1e-6;
  std::uint64_t seed = 7;
};

/// `state.*`: what outlives a run (calibration_state.hpp).
struct StateConfig {
  std::string dir;                ///< "" : no state kept
  bool load_calibration = false;  ///< runs start from the stored calibration
  bool save_calibration = true;   ///< runs and calibrate store what they learned
  std::uint64_t recordings_budget_bytes = std::uint64_t{1} << 30;
};

struct EvaluationConfig {
  /// Seconds of the cruise phase skipped before errors count (the run-in after acceleration).
  double skip_s = 0.1;
  /// false: while the reference cruises (after skip_s); true: the whole motion along the path
  /// (from its first moving step plus skip_s to the step it stands at its end).
  bool whole_motion = false;
};

/// The adaptation of the calibration (paper sec. 2).
struct AdaptConfig {
  control::TestMotionConfig test_motion;
  double settle_s = 0.2;  ///< standing still before and after the test motion
  adapt::TimeScaleConfig time_scale;
  adapt::AdaptationConfig adaptation;
  /// adapt.feedforward.*: the adaptive feedforward (off: the identified model throughout).
  adapt::FeedforwardAdaptationConfig feedforward;
  /// `experiment table1`: passes along the path until the rotation estimate changed by less than
  /// rotation_change_rad over a whole pass (and is accepted), at most max_passes.
  std::size_t max_passes = 6;
  double rotation_change_rad = 1e-4;
};

/// Which robot interface the loop drives.
enum class RobotInterfaceKind : std::uint8_t { kSim, kCanopen, kRsi };

/// `robot.rsi.*`: KUKA RSI. The ethernet file is loaded with the configuration (its errors name
/// its own file and line).
struct RsiConfig {
  std::string config_file;  ///< resolved against the configuration's directory
  drivers::rsi::RsiRobotConfig robot;
};

struct CanopenConfig {
  std::string interface = "vcan0";
  /// The bus's bit rate the drives are set to (doctor checks the interface's; a vcan has none).
  std::uint32_t bitrate = 1000000;
  drivers::canopen::MasterConfig master;
};

/// The hardware trigger (`trigger.*`): GPIO through libgpiod, or simulated.
enum class TriggerKind : std::uint8_t { kSim, kGpiod };
struct TriggerConfig {
  TriggerKind kind = TriggerKind::kSim;
  drivers::GpiodTriggerConfig gpiod;
  drivers::SimTriggerConfig sim;
};

/// Which camera the loop reads (`camera.driver`): the simulated cell's own, a GigE Vision
/// camera through Aravis (real, or the simulated cell served by `sim.gige`), or a V4L2 capture
/// device (real, or the simulated cell written into a V4L2 output by `sim.v4l2`).
enum class CameraKind : std::uint8_t { kSim, kAravis, kV4l2 };
struct CameraConfig {
  CameraKind kind = CameraKind::kSim;
  /// camera.triggered: the cell's camera is exposed by the trigger's pulses (trigger.*).
  bool triggered = false;
  /// camera.fault_injection.pulse_slot_shift: frames tied to a pulse are handed on labelled this
  /// many slots off (tests of the tests: the association check must see it); 0: none.
  std::int64_t pulse_slot_shift = 0;
  drivers::AravisCameraConfig aravis;
  drivers::V4l2CameraConfig v4l2;
  /// Serve the simulated cell's frames as a fake GigE Vision camera on loopback (`sim.gige.*`).
  bool serve_gige = false;
  drivers::sim::GigeSimCameraConfig gige;
  /// Write the simulated cell's frames into a V4L2 output device (`sim.v4l2.*`).
  bool serve_v4l2 = false;
  drivers::sim::V4l2SimOutputConfig v4l2_output;
};

struct AppConfig {
  std::string file;
  rt::ExecutiveConfig executive;  ///< the loop on the wall clock (`run --realtime`)
  rt::CycleSetup cycle;           ///< cycle.feedforward is filled by load_feedforward()
  std::string feedforward_file;
  control::JointVector home_joints = control::JointVector::Zero();
  RobotInterfaceKind robot_interface = RobotInterfaceKind::kSim;
  CanopenConfig canopen;
  RsiConfig rsi;
  TriggerConfig trigger;
  CameraConfig camera;
  drivers::sim::SimCellConfig sim;
  IdentifyConfig identify;
  AdaptConfig adapt;
  EvaluationConfig evaluation;
  StateConfig state;
  /// The live view (docs/live.md): off unless live.enabled or `run --live`.
  bool live_enabled = false;
  LiveConfig live;
  std::size_t live_image_every = 10;
  int live_image_scale = 4;
};

/// Loads and validates @p file with `key.path=value` overrides. Throws ConfigError.
AppConfig load_app_config(const std::string& file, const std::vector<std::string>& overrides);
/// Every key of the schema with its type, default and range, as the schema reads @p file (a
/// default computed from other keys is the one @p file gives). `linetrack schema` prints it;
/// docs/config.md is held to it by a test.
std::vector<ConfigKey> config_schema(const std::string& file);

/// Start joints: inverse kinematics of the reference start pose, seeded by home_joints.
/// Throws ConfigError when the pose is unreachable.
control::JointVector start_joints(const AppConfig& config);

/// Which taps a loaded model must have.
enum class FeedforwardUse {
  kLoop,   ///< a run: with time scaling the model's future taps are identify.future_taps (the
           ///< plan's horizon), with the adaptive feedforward all of identify.*'s taps (its
           ///< windows)
  kPrior,  ///< identify --from-recording's prior (it checks the taps itself)
};

/// Reads an identified feedforward model; checks it against the loop period and, for
/// FeedforwardUse::kLoop, against identify.*'s taps where the config derives figures from them.
control::FeedforwardModel load_feedforward(const AppConfig& config,
                                           FeedforwardUse use = FeedforwardUse::kLoop);

/// Reads a calibration file written by `linetrack calibrate` (keys time_offset_s, scale_error,
/// optical_axis_rotation_rad). Throws ConfigError naming file, line and key.
control::CalibrationParams load_calibration(const std::string& file);

/// Writes a calibration file; @p extra lines (already "key: value") are appended as they are.
void save_calibration(const std::string& file, const control::CalibrationParams& params,
                      const std::vector<std::string>& extra);

/// Writes an identified model in the format load_feedforward() reads.
void save_feedforward(const std::string& file, const control::FeedforwardModel& model,
                      const std::string& comment);

}  // namespace linetrack::firmware
