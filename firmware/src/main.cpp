// The linetrack executable: the deployable application.
#include <CLI/CLI.hpp>
#include <atomic>
#include <csignal>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "linetrack/drivers/can/socketcan_bus.hpp"
#include "linetrack/drivers/canopen/cia402_master.hpp"
#include "linetrack/drivers/mcap/mcap.hpp"
#include "linetrack/drivers/rsi/rsi_robot.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/calibration_state.hpp"
#include "linetrack/firmware/doctor.hpp"
#include "linetrack/firmware/experiment.hpp"
#include "linetrack/firmware/feedforward_refit.hpp"
#include "linetrack/firmware/live_server.hpp"
#include "linetrack/firmware/recording.hpp"
#include "linetrack/firmware/recording_reader.hpp"
#include "linetrack/firmware/replay.hpp"
#include "linetrack/firmware/service.hpp"
#include "linetrack/firmware/sim_job.hpp"
#include "linetrack/firmware/sim_session.hpp"
#include "linetrack/firmware/trigger_test.hpp"
#include "robot_link.hpp"
#include "state_commands.hpp"
#include "tool_commands.hpp"

namespace {
std::atomic<bool> g_stop{false};
extern "C" void on_signal(int /*signal*/) { g_stop.store(true); }
/// SIGINT and SIGTERM set g_stop: a loop on the wall clock brakes the arm to rest and returns.
/// --live-wait: the run starts once a client of the live view has subscribed.
void wait_for_live_client(linetrack::firmware::LiveServer* live, bool wait) {
  if (live == nullptr || !wait) {
    return;
  }
  std::cerr << "linetrack: waiting for a live view client to subscribe (--live-wait)\n";
  // Half a second without a new subscription: a client subscribes channel by channel.
  if (!live->wait_for_subscription(std::chrono::seconds(60), std::chrono::milliseconds(500),
                                   &g_stop)) {
    throw std::runtime_error(g_stop.load() ? "--live-wait: stopped while waiting for a client"
                                           : "--live-wait: no client subscribed within 60 s");
  }
}

void install_stop_signals() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}
}  // namespace

int main(int argc, char** argv) {
  using namespace linetrack::firmware;
  CLI::App app{"linetrack: camera-guided fast line tracking with a two-level controller"};
  app.set_version_flag("--version", std::string("linetrack ") + LINETRACK_VERSION_TEXT);
  app.require_subcommand(1);

  std::string config_file;
  std::vector<std::string> overrides;
  RunOptions run_options;
  bool json = false;
  double duration = 0.0;

  CLI::App* run = app.add_subcommand(
      "run", "the task: on the simulated cell's virtual clock, or --realtime through the robot");
  run->add_option("-c,--config", config_file, "cell configuration (YAML)")->required();
  run->add_option("--set", overrides, "override a key: key.path=value (repeatable)");
  run->add_option("--duration", duration, "simulated seconds (default: the path plus 0.5 s)")
      ->check(CLI::Range(1e-3, 1e5));
  run->add_option("--csv", run_options.csv_file, "write one row per cycle");
  run->add_flag("--json", json, "print the summary as one JSON object");
  std::string calibration_file;
  run->add_option("--calibration", calibration_file,
                  "start with a calibration file from `calibrate`");
  std::size_t passes = 1;
  run->add_option("--passes", passes,
                  "virtual clock: this many passes along the path in one session (the "
                  "adaptations carry over), one summary line each")
      ->check(CLI::Range(1, 1000));
  std::string save_feedforward_file;
  run->add_option("--save-feedforward", save_feedforward_file,
                  "with --passes and adapt.feedforward.enabled: write the adapted model at the "
                  "end (the format of control.feedforward_file)");
  run->add_flag("--adapt", run_options.adapt_online,
                "adapt the camera rotation during the run (adaptation thread)");
  bool realtime = false;
  bool require_rt = false;
  std::string record_file;
  std::string record_frames = "rows";
  run->add_option("--record", record_file,
                  "record the run to an MCAP file (auto: into state.dir/recordings)");
  run->add_option("--record-frames", record_frames,
                  "rows: the rows the loop read (default); full: whole frames")
      ->check(CLI::IsMember({"rows", "full"}));
  std::string live_endpoint;
  bool live_wait = false;
  run->add_option("--live", live_endpoint,
                  "serve the live view (Foxglove WebSocket protocol) on [ADDR:]PORT (live.*; "
                  "port 0: a free one)");
  run->add_flag("--live-wait", live_wait,
                "with --live: start the run once a client has subscribed (at most 60 s)");
  run->add_flag("--realtime", realtime, "run on the wall clock under the RT executive");
  run->add_flag("--require-rt", require_rt,
                "with --realtime: fail (exit code 3) without real-time scheduling");

  std::string calib_out = "calibration.yaml";
  CLI::App* calib = app.add_subcommand("calibrate", "run the test motion and estimate dk and dm");
  calib->add_option("-c,--config", config_file, "cell configuration (YAML)")->required();
  calib->add_option("--set", overrides, "override a key: key.path=value (repeatable)");
  calib->add_option("--out", calib_out, "calibration file to write");
  calib->add_flag("--json", json, "print the result as one JSON object");

  std::string experiment_name;
  std::string out_dir = "table1";
  CLI::App* experiment = app.add_subcommand("experiment", "reproduce an experiment of the paper");
  experiment->add_option("name", experiment_name, "experiment: table1")
      ->required()
      ->check(CLI::IsMember({"table1"}));
  experiment->add_option("-c,--config", config_file, "cell configuration (YAML)")->required();
  experiment->add_option("--set", overrides, "override a key: key.path=value (repeatable)");
  experiment->add_option("--out", out_dir, "directory for table1.md, table1.csv, figure4.png");
  experiment->add_flag("--json", json, "print the table as one JSON object");

  std::string out_file;
  CLI::App* ident =
      app.add_subcommand("identify", "identify the feedforward from an excitation run");
  ident->add_option("-c,--config", config_file, "cell configuration (YAML)")->required();
  ident->add_option("--set", overrides, "override a key: key.path=value (repeatable)");
  ident->add_option("--out", out_file, "model file (default: control.feedforward_file)");
  std::vector<std::string> from_recordings;
  ident->add_option("--from-recording", from_recordings,
                    "no excitation: refit control.feedforward_file's model on recorded runs "
                    "(run --record; repeatable, the last judges the fit of the others)");
  bool validate_only = false;
  ident->add_flag("--validate", validate_only,
                  "no fit: validate control.feedforward_file (the simulated cell), per joint");

  std::string replay_file;
  bool check = false;
  CLI::App* replay_cmd = app.add_subcommand(
      "replay", "feed a recording's driver inputs to the cycle (virtual clock) and compare");
  replay_cmd->add_option("file", replay_file, "recording (.mcap)")->required();
  replay_cmd->add_option("--set", overrides, "what-if: override a key of the recorded config");
  replay_cmd->add_flag("--check", check, "compare every output with the recording, bit for bit");
  replay_cmd->add_flag("--json", json, "print the summary as one JSON object");
  std::string fix_file;
  std::string fix_out;
  CLI::App* fix_cmd = app.add_subcommand(
      "record-fix", "recover a cut-off or damaged recording up to its last good chunk");
  fix_cmd->add_option("file", fix_file, "damaged recording")->required();
  fix_cmd->add_option("--out", fix_out, "output (default: FILE with .fixed.mcap)");

  std::size_t trigger_count = 100;
  CLI::App* trigger_cmd = app.add_subcommand(
      "trigger-test", "fire N triggers and report trigger, strobe and association timing");
  trigger_cmd->add_option("-c,--config", config_file, "cell configuration (YAML)")->required();
  trigger_cmd->add_option("--set", overrides, "override a key: key.path=value");
  trigger_cmd->add_option("--count", trigger_count, "pulses to fire (default 100)")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1000000}));
  trigger_cmd->add_flag("--json", json, "print the report as one JSON object");

  CLI::App* doctor_cmd = app.add_subcommand(
      "doctor", "check this host against a cell's configuration: PASS / WARN / FAIL and the fix");
  doctor_cmd->add_option("-c,--config", config_file,
                         "cell configuration (YAML); without it the loop's defaults");
  doctor_cmd->add_option("--set", overrides, "override a key: key.path=value");
  double probe_s = 10.0;
  doctor_cmd->add_option("--probe", probe_s, "seconds of the latency probe (0: none; default 10)")
      ->check(CLI::Range(0.0, 3600.0));
  doctor_cmd->add_flag("--json", json, "print the report as one JSON object");

  std::string state_action;
  CLI::App* state_cmd = app.add_subcommand(
      "calibration", "show or reset the calibration the runs learned for a cell (state.dir)");
  state_cmd->add_option("action", state_action, "show | reset")
      ->required()
      ->check(CLI::IsMember({"show", "reset"}));
  state_cmd->add_option("-c,--config", config_file, "cell configuration (YAML)")->required();
  state_cmd->add_option("--set", overrides, "override a key: key.path=value");
  state_cmd->add_flag("--json", json, "print the stored set as one JSON object");

  CLI::App* schema_cmd = app.add_subcommand(
      "schema", "print every configuration key: type, default, range (docs/config.md explains)");
  schema_cmd
      ->add_option("-c,--config", config_file,
                   "a cell configuration: defaults computed from other keys are read from it")
      ->required();

  CLI11_PARSE(app, argc, argv);

  if (schema_cmd->parsed()) {
    return schema_command(config_file);
  }
  if (state_cmd->parsed()) {
    return calibration_state_command(state_action, config_file, overrides, json);
  }
  if (doctor_cmd->parsed()) {
    return doctor_command(config_file, overrides, probe_s, json);
  }
  if (trigger_cmd->parsed()) {
    return trigger_test_command(config_file, overrides, trigger_count, json);
  }
  if (replay_cmd->parsed()) {
    return replay_command(replay_file, overrides, check, json);
  }
  if (fix_cmd->parsed()) {
    return record_fix_command(fix_file, fix_out);
  }

  try {
    const AppConfig config = load_app_config(config_file, overrides);
    if (experiment->parsed()) {
      // Through the configured robot interface (rsi: in real time, clocked by the robot; the arm
      // brakes to rest on SIGINT/SIGTERM), or on the simulated cell's virtual clock.
      const std::unique_ptr<RobotLink> link = open_robot_link(config, "experiment", true);
      Table1 table;
      try {
        if (link->robot() != nullptr) {
          install_stop_signals();
        }
        table = run_table1(config, out_dir, link.get(), &g_stop);
      } catch (...) {
        link->finish();
        throw;
      }
      link->finish();
      if (json) {
        if (link->rsi) {
          const RsiSummary rsi = make_rsi_summary(*link->rsi, 0);
          print_table1_json(std::cout, table, &rsi);
        } else {
          print_table1_json(std::cout, table);
        }
      } else {
        print_table1_text(std::cout, table);
        if (link->rsi) {
          print_rsi_text(std::cout, make_rsi_summary(*link->rsi, 0));
        }
        std::cout << "wrote " << out_dir << "/table1.md, " << out_dir << "/table1.csv, " << out_dir
                  << "/figure4.png\n";
      }
      return 0;
    }
    if (calib->parsed()) {
      // Through the configured robot interface: an external robot runs the test motion in real
      // time (the arm brakes to rest on SIGINT/SIGTERM), the cell's camera rendering from it.
      // state.load_calibration: from the stored set (its rotation maps the image points the
      // estimate of dk and dm is made from), else from the nominal calibration.
      const linetrack::control::CalibrationParams start = initial_calibration(config, std::cerr);
      const std::unique_ptr<RobotLink> link = open_robot_link(config, "calibrate", true);
      CalibrationResult r;
      try {
        if (link->robot() != nullptr) {
          install_stop_signals();
          SimSession session(config, start, false, /*lockstep=*/false, link->robot());
          RealtimeOptions ro;
          ro.executive = config.executive;
          ro.cycle_source = link->cycle_source();
          r = session.calibrate_realtime(ro, &g_stop);
        } else {
          SimSession session(config, start, false);
          r = session.calibrate();
        }
      } catch (...) {
        link->finish();
        throw;
      }
      link->finish();
      if (r.external && !json) {
        std::cout << "through robot.interface "
                  << (config.robot_interface == RobotInterfaceKind::kRsi ? "rsi" : "canopen")
                  << ": " << r.cycles << " cycles, " << r.limit_violations
                  << " limit violations of the loop's setpoints\n";
        if (link->rsi) {
          print_rsi_text(std::cout, make_rsi_summary(*link->rsi, 0));
        }
      }
      print_calibration(json, std::cout, r, config);
      if (!r.estimate.accepted) {
        std::cerr << "linetrack: error: estimate not accepted: " << r.estimate.reason << "\n";
        return 1;
      }
      linetrack::control::CalibrationParams written = calibration_params(r);
      written.optical_axis_rotation_rad = start.optical_axis_rotation_rad;  // the one it used
      save_calibration(calib_out, written, calibration_lines(r));
      store_calibrate_result(config, r, "calibrate -c " + config_file, std::cerr);
      if (!json) {
        std::cout << "wrote " << calib_out << "\n";
      }
      return 0;
    }
    if (run->parsed()) {
      if (duration > 0.0) {
        run_options.duration_s = duration;
      }
      run_options.initial = calibration_file.empty() ? initial_calibration(config, std::cerr)
                                                     : load_calibration(calibration_file);
      if (record_file == "auto") {
        record_file = new_recording_path(config).string();
        (void)prune_recordings(config, {});
      }
      if (live_wait && live_endpoint.empty() && !config.live_enabled) {
        throw ConfigError("--live-wait: needs --live or live.enabled: true");
      }
      // Declared before the recorder that feeds it: it outlives it.
      std::unique_ptr<LiveServer> live;
      if (!live_endpoint.empty() || config.live_enabled) {
        LiveConfig lc = config.live;
        if (!live_endpoint.empty()) {
          parse_live_endpoint(live_endpoint, lc);
        }
        live = std::make_unique<LiveServer>(lc, live_channels());
        std::cerr << "linetrack: live view on ws://"
                  << (lc.address.find(':') != std::string::npos ? "[" + lc.address + "]"
                                                                : lc.address)
                  << ":" << live->port() << "/ (Foxglove WebSocket protocol)\n";
      }
      std::unique_ptr<Recorder> recorder;
      if (!record_file.empty() || live) {
        RecordingOptions ro;
        ro.file = record_file;
        ro.live = live.get();
        ro.live_image_every = config.live_image_every;
        ro.live_image_scale = config.live_image_scale;
        ro.full_frames = record_frames == "full";
        ro.wait_for_space = !realtime;  // the wall-clock loop never waits: it drops and counts
        ro.config_file = config_file;
        ro.overrides = overrides;
        for (int i = 0; i < argc; ++i) {
          ro.command += (i > 0 ? " " : "") + std::string(argv[i]);
        }
        recorder = std::make_unique<Recorder>(ro, config);
        run_options.recorder = recorder.get();
      }
      auto finish_recording = [&] {
        if (recorder) {
          recorder->finish();
          std::cerr << "linetrack: " << (record_file.empty() ? "sent " : "recorded ")
                    << recorder->cycles_written() << " cycles "
                    << (record_file.empty() ? "to the live view" : "to " + record_file) << " ("
                    << recorder->cycles_dropped() << " cycles and " << recorder->frames_dropped()
                    << " frames dropped by full rings)\n";
        }
        if (live) {
          live->stop();
          print_live_stats(std::cerr, live->stats());
        }
        if (recorder && !record_file.empty()) {
          const std::size_t pruned = prune_recordings(config, record_file);
          if (pruned > 0) {
            std::cerr << "linetrack: removed the " << pruned
                      << " oldest recordings (state.recordings_budget_mb)\n";
          }
        }
      };
      if (config.camera.kind != CameraKind::kSim && !realtime) {
        throw ConfigError(config.file + ": camera.driver: " +
                          (config.camera.kind == CameraKind::kAravis ? "aravis" : "v4l2") +
                          " streams in real time: use run --realtime");
      }
      if ((realtime && passes > 1) || (!save_feedforward_file.empty() && passes == 1)) {
        throw ConfigError(realtime ? "--passes: the virtual clock only (not with --realtime)"
                                   : "--save-feedforward: needs --passes above 1");
      }
      if (realtime && !run_options.csv_file.empty()) {
        // Refused before any robot interface starts (nothing half-started).
        throw ConfigError("--csv: not available with --realtime (the loop does no file I/O)");
      }
      const std::unique_ptr<RobotLink> link = open_robot_link(config, "run", realtime);
      auto* const master = link->master.get();
      auto* const rsi_robot = link->rsi.get();
      linetrack::drivers::RobotInterface* external_robot = link->robot();
      if (realtime) {
        install_stop_signals();
        SimSession session(config, run_options.initial, run_options.adapt_online,
                           /*lockstep=*/false, external_robot);
        RealtimeOptions ro;
        ro.executive = config.executive;
        ro.cycle_source = link->cycle_source();
        ro.require_rt = require_rt;
        const ServiceNotifier service;
        ro.service = &service;
        RunSummary summary;
        wait_for_live_client(live.get(), live_wait);
        try {
          summary = session.run_realtime(run_options, ro, &g_stop);
        } catch (const RtUnavailableError& e) {
          std::cerr << "linetrack: error: " << e.what() << "\n";
          return kExitNoRealtime;
        }
        finish_recording();
        link->finish();
        if (master != nullptr) {
          summary.canopen = master->stats();
          summary.robot_fault = master->fault_text();
          summary.fault = summary.fault || master->faulted();
        }
        if (rsi_robot != nullptr) {
          summary.rsi = make_rsi_summary(*rsi_robot, summary.cycles_without_robot);
          summary.robot_fault = summary.rsi->fault;
          summary.fault = summary.fault || !summary.rsi->fault.empty();
        }
        if (!summary.rt_ok) {
          std::cerr << "linetrack: warning: the loop runs without real-time guarantees: "
                    << summary.rt_problems << "\n";
        }
        store_run_calibration(config, summary, "run --realtime --adapt -c " + config_file,
                              std::cerr);
        if (json) {
          print_summary_json(std::cout, summary);
        } else {
          print_summary_text(std::cout, summary);
        }
        return summary.fault || summary.vision_lost ? 1 : 0;
      }
      if (passes > 1) {
        if (run_options.recorder != nullptr || !run_options.csv_file.empty()) {
          throw ConfigError("--passes: not with --record, --live or --csv (one pass per file)");
        }
        if (!save_feedforward_file.empty() && !config.adapt.feedforward.enabled) {
          throw ConfigError("--save-feedforward: needs adapt.feedforward.enabled: true");
        }
        SimSession session(config, run_options.initial, run_options.adapt_online);
        nlohmann::json all = nlohmann::json::array();
        bool bad = false;
        for (std::size_t p = 1; p <= passes; ++p) {
          const RunSummary s = session.run_pass(run_options);
          bad = bad || s.fault || s.vision_lost;
          if (json) {
            std::ostringstream one;
            print_summary_json(one, s);
            all.push_back(nlohmann::json::parse(one.str()));
          } else {
            print_pass_line(std::cout, p, s);
          }
          if (s.fault || s.vision_lost) {
            break;
          }
        }
        if (json) {
          std::cout << nlohmann::json{{"passes", all}}.dump(2) << "\n";
        }
        if (!save_feedforward_file.empty()) {
          std::ostringstream comment;
          comment << "adapted by `run --passes " << passes << "` from " << config.feedforward_file
                  << " on " << config.file << " (model version "
                  << session.cycle_feedforward().version << ")";
          save_feedforward(save_feedforward_file, session.cycle_feedforward(), comment.str());
          std::cerr << "linetrack: wrote " << save_feedforward_file << "\n";
        }
        return bad ? 1 : 0;
      }
      wait_for_live_client(live.get(), live_wait);
      const RunSummary summary = run_sim(config, run_options);
      finish_recording();
      store_run_calibration(config, summary, "run --adapt -c " + config_file, std::cerr);
      if (json) {
        print_summary_json(std::cout, summary);
      } else {
        print_summary_text(std::cout, summary);
      }
      // A driver's fault (the simulated camera's, injected) ends a virtual run, too.
      return summary.fault || summary.vision_lost ? 1 : 0;
    }
    auto print_per_joint = [](const IdentifyResult& r) {
      if (!r.per_joint) {
        return;
      }
      std::cout << "per joint (RMS, urad):   plain   with the model\n";
      for (std::size_t j = 0; j < r.joint_rms_plain_rad.size(); ++j) {
        std::cout << "  joint " << j + 1 << "  " << std::setw(12) << std::fixed
                  << std::setprecision(1) << r.joint_rms_plain_rad[j] * 1e6 << std::setw(12)
                  << r.joint_rms_feedforward_rad[j] * 1e6 << "\n";
      }
      std::cout.unsetf(std::ios::fixed);
      std::cout << std::setprecision(6);
    };
    if (validate_only) {
      if (config.robot_interface != RobotInterfaceKind::kSim) {
        throw ConfigError("identify --validate: the simulated cell only (robot.interface sim)");
      }
      const IdentifyResult r = validate_feedforward(config, load_feedforward(config));
      std::cout << "validated " << config.feedforward_file << ": RMS joint tracking error "
                << r.rms_error_plain_rad << " rad plain, " << r.rms_error_feedforward_rad
                << " rad with the model (ratio "
                << r.rms_error_plain_rad / r.rms_error_feedforward_rad << ")\n";
      print_per_joint(r);
      return 0;
    }
    if (!from_recordings.empty()) {
      if (validate_only) {
        throw ConfigError("identify: --from-recording and --validate exclude each other");
      }
      const RefitResult r = refit_feedforward(config, from_recordings);
      const std::string target = out_file.empty() ? config.feedforward_file : out_file;
      std::ostringstream comment;
      comment << "refitted by identify --from-recording on " << r.files.size() << " recording(s), "
              << r.model.samples << " rows, pulled toward "
              << std::filesystem::path(config.feedforward_file).filename().string()
              << " (identify.prior_weight " << config.identify.prior_weight << ")";
      save_feedforward(target, r.model, comment.str());
      for (const RecordingEvidence& f : r.files) {
        std::cout << f.file << ": " << f.cycles << " cycles, " << f.rows << " rows\n";
      }
      std::cout << "refitted " << r.model.future_taps << " future + " << r.model.past_taps
                << " past + " << r.model.cross_taps << " cross taps per joint from "
                << r.model.samples << " rows\n";
      std::cout << "residual (RMS, urad): all recordings, the model before / refitted"
                << (r.held_out ? "; the last recording, refitted without it" : "") << "\n";
      for (std::size_t j = 0; j < linetrack::control::kJoints; ++j) {
        std::cout << "  joint " << j + 1 << "  " << std::setw(10) << std::fixed
                  << std::setprecision(1) << r.prior_rms_rad[j] * 1e6 << std::setw(10)
                  << r.refit_rms_rad[j] * 1e6;
        if (r.held_out) {
          std::cout << "  |" << std::setw(10) << r.held_prior_rms_rad[j] * 1e6 << std::setw(10)
                    << r.held_refit_rms_rad[j] * 1e6;
        }
        std::cout << "\n";
      }
      std::cout.unsetf(std::ios::fixed);
      std::cout << "wrote " << target << "\n";
      return 0;
    }
    // Through the configured robot interface: an external robot is driven in real time (the
    // arm brakes to rest on SIGINT/SIGTERM).
    const std::unique_ptr<RobotLink> link = open_robot_link(config, "identify", true);
    if (link->robot() != nullptr) {
      install_stop_signals();
    }
    IdentifyResult r;
    try {
      r = identify(config, link.get(), &g_stop);
    } catch (...) {
      link->finish();
      throw;
    }
    link->finish();
    const std::string target = out_file.empty() ? config.feedforward_file : out_file;
    std::ostringstream comment;
    comment << "from " << config.file << "; validation RMS joint error: plain "
            << r.rms_error_plain_rad << " rad, with feedforward " << r.rms_error_feedforward_rad
            << " rad";
    save_feedforward(target, r.model, comment.str());
    std::cout << "identified " << r.model.future_taps << " future + " << r.model.past_taps
              << " past taps per joint from " << r.model.samples << " samples\n"
              << "validation: RMS joint tracking error " << r.rms_error_plain_rad << " rad plain, "
              << r.rms_error_feedforward_rad << " rad with feedforward (ratio "
              << r.rms_error_plain_rad / r.rms_error_feedforward_rad << ")\n";
    print_per_joint(r);
    if (r.external) {
      std::cout << "through robot.interface "
                << (config.robot_interface == RobotInterfaceKind::kRsi ? "rsi" : "canopen") << ": "
                << r.cycles << " cycles, " << r.missing_samples << " without a joint sample, "
                << r.robot_moved_on << " where the robot held or moved on (left out of the fit), "
                << r.limited_cycles << " limited; validation over " << r.validation_kept_plain
                << " (plain) and " << r.validation_kept_feedforward << " (with the model) of "
                << r.validation_steps << " steps, the rest within 0.5 s after a hold\n";
      if (link->rsi) {
        print_rsi_text(std::cout, make_rsi_summary(*link->rsi, 0));
      }
    }
    std::cout << "wrote " << target << "\n";
    return 0;
  } catch (const ConfigError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return kExitConfig;
  } catch (const linetrack::drivers::rsi::RsiError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  } catch (const linetrack::drivers::canopen::CanopenError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  } catch (const linetrack::drivers::CameraError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  } catch (const TaskError& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "linetrack: error: " << e.what() << "\n";
    return 1;
  }
}
