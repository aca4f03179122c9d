#include "linetrack/firmware/sim_job.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <fstream>
#include <iomanip>
#include <limits>
#include <nlohmann/json.hpp>
#include <numbers>
#include <random>
#include <thread>

#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/firmware/progress.hpp"
#include "linetrack/firmware/sim_session.hpp"
#include "linetrack/rt/cycle.hpp"
#include "rsi_summary.hpp"
#include "trajectory_session.hpp"

namespace linetrack::firmware {
namespace {

double seconds(std::chrono::nanoseconds t) { return static_cast<double>(t.count()) * 1e-9; }

drivers::JointArray to_array(const control::JointVector& q) {
  drivers::JointArray a{};
  for (std::size_t j = 0; j < 6; ++j) {
    a[j] = q[static_cast<Eigen::Index>(j)];
  }
  return a;
}

control::JointVector read_joints(drivers::RobotInterface& robot) {
  drivers::JointSample s;
  if (robot.read_joints_rt(s) != drivers::DriverStatus::kOk) {
    throw std::runtime_error("robot interface gave no joint sample at start-up");
  }
  control::JointVector q;
  for (std::size_t j = 0; j < 6; ++j) {
    q[static_cast<Eigen::Index>(j)] = s.position[j];
  }
  return q;
}

/// A multisine per joint with random phases, scaled to respect velocity and acceleration limits.
struct Excitation {
  std::vector<std::vector<double>> freq;
  std::vector<std::vector<double>> phase;
  std::array<double, 6> amplitude{};
  double ramp_s = 1.0;
  control::JointVector at(const control::JointVector& centre, double t) const {
    control::JointVector q = centre;
    const double env = std::min({1.0, t / ramp_s});
    for (std::size_t j = 0; j < 6; ++j) {
      double v = 0.0;
      for (std::size_t i = 0; i < freq[j].size(); ++i) {
        v += std::sin(2.0 * std::numbers::pi * freq[j][i] * t + phase[j][i]);
      }
      q[static_cast<Eigen::Index>(j)] +=
          env * amplitude[j] * v / std::sqrt(static_cast<double>(freq[j].size()));
    }
    return q;
  }
};

Excitation make_excitation(const AppConfig& c, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  Excitation e;
  constexpr std::size_t kSines = 24;
  e.freq.resize(6);
  e.phase.resize(6);
  for (std::size_t j = 0; j < 6; ++j) {
    double worst_acc = 0.0;
    double worst_vel = 0.0;
    for (std::size_t i = 0; i < kSines; ++i) {
      // Log-spaced band with jitter so the joints are not excited identically.
      const double a = static_cast<double>(i) + uni(rng);
      const double f =
          c.identify.min_frequency_hz *
          std::pow(c.identify.max_frequency_hz / c.identify.min_frequency_hz, a / kSines);
      e.freq[j].push_back(f);
      e.phase[j].push_back(2.0 * std::numbers::pi * uni(rng));
      worst_vel += 2.0 * std::numbers::pi * f;
      worst_acc += std::pow(2.0 * std::numbers::pi * f, 2);
    }
    const double n = std::sqrt(static_cast<double>(kSines));
    const auto jj = static_cast<Eigen::Index>(j);
    double amp = c.identify.amplitude_rad;
    amp = std::min(amp, 0.5 * c.cycle.limits.velocity_max[jj] * n / worst_vel);
    amp = std::min(amp, 0.5 * c.cycle.limits.acceleration_max[jj] * n / worst_acc);
    e.amplitude[j] = amp;
  }
  return e;
}

/// Sends @p commanded through the robot interface of a fresh cell; returns the measured joints.
std::vector<control::JointVector> drive(Progress& progress, const std::string& what,
                                        const AppConfig& c, const control::JointVector& q0,
                                        const std::vector<control::JointVector>& commanded) {
  drivers::sim::SimCell cell(c.sim, q0);
  std::vector<control::JointVector> measured;
  measured.reserve(commanded.size());
  for (std::size_t k = 0; k < commanded.size(); ++k) {
    if ((k & 1023U) == 0) {
      progress.update(static_cast<double>(k), static_cast<double>(commanded.size()), what);
    }
    measured.push_back(read_joints(cell.robot()));
    drivers::JointSetpoint sp;
    sp.stamp = static_cast<std::int64_t>(k) * c.cycle.period;
    sp.position = to_array(commanded[k]);
    cell.robot().send_setpoint_rt(sp);
    cell.advance_rt();
  }
  return measured;
}

/// RMS of (measured - desired) over the middle 80 % of a recorded run. With @p usable: only
/// where the arm has followed the trajectory's own commands for @p settle steps (after a
/// controller hold the arm's response to it lasts); @p kept counts the steps used.
double rms_tracking_error(const std::vector<control::JointVector>& measured,
                          const std::vector<control::JointVector>& desired,
                          const std::vector<std::uint8_t>& usable, std::size_t settle,
                          std::size_t& kept) {
  const std::size_t n = desired.size();
  const std::size_t skip = n / 10;
  double e = 0.0;
  kept = 0;
  std::size_t clean_since = 0;
  for (std::size_t k = 0; k + skip < n; ++k) {
    if (!usable.empty() && usable[k] == 0) {
      clean_since = k + 1;
    }
    if (k >= skip && k >= clean_since + (clean_since > 0 ? settle : 0)) {
      e += (measured[k] - desired[k]).squaredNorm();
      ++kept;
    }
  }
  return kept > 0 ? std::sqrt(e / (6.0 * static_cast<double>(kept)))
                  : std::numeric_limits<double>::quiet_NaN();
}

/// The feedforward command for each step of @p qd (the window clamped at both ends).
void feedforward_commands(const control::FeedforwardModel& model,
                          const std::vector<control::JointVector>& qd,
                          std::vector<control::JointVector>& out) {
  const std::size_t n = qd.size();
  control::DesiredWindow w;
  for (std::size_t k = 0; k < n; ++k) {
    for (std::ptrdiff_t i = -static_cast<std::ptrdiff_t>(control::kMaxPastTaps);
         i <= static_cast<std::ptrdiff_t>(control::kMaxFutureTaps); ++i) {
      const auto idx = std::clamp<std::ptrdiff_t>(static_cast<std::ptrdiff_t>(k) + i, 0,
                                                  static_cast<std::ptrdiff_t>(n) - 1);
      w.at(i) = qd[static_cast<std::size_t>(idx)];
    }
    out[k] = control::apply_feedforward_rt(model, w);
  }
}

/// identify through an external robot: the excitation and both validation runs in one RT
/// session from where the arm stands, back there and at rest between them; the model is fitted
/// (in this thread) while the arm runs the plain validation.
IdentifyResult identify_external(const AppConfig& c, RobotLink& link,
                                 const std::atomic<bool>* stop) {
  const control::JointVector q0 = read_robot_joints(*link.robot());
  const double period_s = seconds(c.cycle.period);
  const auto n = static_cast<std::size_t>(std::llround(c.identify.duration_s / period_s));
  const auto settle = static_cast<std::size_t>(std::llround(1.0 / period_s));
  const Excitation ex = make_excitation(c, c.identify.seed);
  const Excitation val = make_excitation(c, c.identify.seed + 1000003);
  std::vector<TrajectorySegment> seg(6);
  seg[0].target.resize(n);
  seg[2].target.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    seg[0].target[k] = ex.at(q0, static_cast<double>(k) * period_s);
    seg[2].target[k] = val.at(q0, static_cast<double>(k) * period_s);
  }
  seg[0].record = true;
  seg[2].record = true;
  seg[4].record = true;
  for (const std::size_t i : {1, 3, 5}) {
    seg[i].target.assign(settle, q0);  // back where it started, at rest
  }
  seg[4].target.assign(n, q0);  // the feedforward commands, written below before the gate opens
  std::atomic<bool> model_ready{false};
  seg[4].gate = &model_ready;
  std::atomic<std::size_t> done{0};
  std::atomic<bool> ended{false};
  TrajectoryStats stats;
  std::exception_ptr failure;
  std::thread session([&] {
    try {
      stats = run_trajectory_session(c, link, q0, seg, done, stop);
    } catch (...) {
      failure = std::current_exception();
    }
    ended.store(true, std::memory_order_release);
  });
  IdentifyResult result;
  bool fitted = false;
  std::string fit_error;
  while (!ended.load(std::memory_order_acquire)) {
    if (!fitted && done.load(std::memory_order_acquire) >= 1) {
      fitted = true;
      try {
        result.model = control::identify_feedforward(
            seg[0].sent, seg[0].measured, c.cycle.period, c.identify.future_taps,
            c.identify.past_taps, c.identify.cross_taps, c.identify.ridge, seg[0].usable);
        feedforward_commands(result.model, seg[2].target, seg[4].target);
      } catch (const std::exception& e) {
        fit_error = e.what();
        seg[4].target.assign(n, q0);  // the arm only holds: no run with a model that failed
      }
      model_ready.store(true, std::memory_order_release);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  session.join();
  if (failure) {
    std::rethrow_exception(failure);
  }
  result.external = true;
  result.cycles = stats.cycles;
  result.missing_samples = stats.missing_samples;
  result.robot_moved_on = stats.robot_moved_on;
  result.limited_cycles = stats.limited;
  if (stats.end != RunEnd::kCompleted) {
    const std::string fault = link.fault_text();
    throw TaskError(std::string("identify: the run ended early (") + to_string(stats.end) +
                    (fault.empty() ? "" : ": " + fault) + "); the arm was brought to rest" +
                    (stats.at_rest ? "" : " (not confirmed)") + "; nothing written");
  }
  if (!fit_error.empty()) {
    throw TaskError("identify: " + fit_error + " (" + std::to_string(stats.missing_samples) +
                    " cycles without a joint sample, " + std::to_string(stats.robot_moved_on) +
                    " where the robot held); nothing written");
  }
  // The validation is of the model: the steps within 0.5 s after a controller hold are the
  // arm's response to that, not to the model, and are left out (counted). Commands the limiter
  // changed stay in: they are what the model asks of this arm.
  const auto after = static_cast<std::size_t>(std::llround(0.5 / period_s));
  std::size_t kept_plain = 0;
  std::size_t kept_ff = 0;
  result.rms_error_plain_rad =
      rms_tracking_error(seg[2].measured, seg[2].target, seg[2].usable, after, kept_plain);
  result.rms_error_feedforward_rad =
      rms_tracking_error(seg[4].measured, seg[2].target, seg[4].usable, after, kept_ff);
  result.validation_steps = n - 2 * (n / 10);
  result.validation_kept_plain = kept_plain;
  result.validation_kept_feedforward = kept_ff;
  return result;
}

}  // namespace

namespace {

/// Tracks `identify`'s validation multisine on the simulated cell, plain and with
/// result.model, and fills the result's errors (all joints and per joint, middle 80 %).
void validate(const AppConfig& c, const control::JointVector& q0, std::size_t n, Progress& progress,
              IdentifyResult& result) {
  const double period_s = seconds(c.cycle.period);
  const Excitation val = make_excitation(c, c.identify.seed + 1000003);
  std::vector<control::JointVector> qd(n);
  for (std::size_t k = 0; k < n; ++k) {
    qd[k] = val.at(q0, static_cast<double>(k) * period_s);
  }
  std::vector<control::JointVector> uff(n);
  feedforward_commands(result.model, qd, uff);
  const auto y_plain = drive(progress, "validation, plain", c, q0, qd);
  const auto y_ff = drive(progress, "validation, with the model", c, q0, uff);
  control::JointVector e_plain = control::JointVector::Zero();
  control::JointVector e_ff = control::JointVector::Zero();
  const std::size_t skip = n / 10;
  for (std::size_t k = skip; k + skip < n; ++k) {
    e_plain += (y_plain[k] - qd[k]).cwiseAbs2();
    e_ff += (y_ff[k] - qd[k]).cwiseAbs2();
  }
  const double cnt = static_cast<double>(n - 2 * skip);
  result.rms_error_plain_rad = std::sqrt(e_plain.sum() / (cnt * 6.0));
  result.rms_error_feedforward_rad = std::sqrt(e_ff.sum() / (cnt * 6.0));
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    const auto jj = static_cast<Eigen::Index>(j);
    result.joint_rms_plain_rad[j] = std::sqrt(e_plain[jj] / cnt);
    result.joint_rms_feedforward_rad[j] = std::sqrt(e_ff[jj] / cnt);
  }
  result.per_joint = true;
}

}  // namespace

IdentifyResult validate_feedforward(const AppConfig& c, const control::FeedforwardModel& model) {
  const control::JointVector q0 = start_joints(c);
  const auto n =
      static_cast<std::size_t>(std::llround(c.identify.duration_s / seconds(c.cycle.period)));
  Progress progress("validate");
  IdentifyResult result;
  result.model = model;
  validate(c, q0, n, progress, result);
  return result;
}

IdentifyResult identify(const AppConfig& c, RobotLink* link, const std::atomic<bool>* stop) {
  if (link != nullptr && link->robot() != nullptr) {
    return identify_external(c, *link, stop);
  }
  const control::JointVector q0 = start_joints(c);
  const double period_s = seconds(c.cycle.period);
  const auto n = static_cast<std::size_t>(std::llround(c.identify.duration_s / period_s));
  const Excitation ex = make_excitation(c, c.identify.seed);
  std::vector<control::JointVector> u(n);
  for (std::size_t k = 0; k < n; ++k) {
    u[k] = ex.at(q0, static_cast<double>(k) * period_s);
  }
  Progress progress("identify");
  const std::vector<control::JointVector> y = drive(progress, "excitation run", c, q0, u);
  IdentifyResult result;
  result.model =
      control::identify_feedforward(u, y, c.cycle.period, c.identify.future_taps,
                                    c.identify.past_taps, c.identify.cross_taps, c.identify.ridge);

  validate(c, q0, n, progress, result);
  return result;
}

const char* to_string(RunEnd end) noexcept {
  switch (end) {
    case RunEnd::kCompleted:
      return "completed";
    case RunEnd::kDuration:
      return "duration";
    case RunEnd::kSignal:
      return "signal";
    case RunEnd::kVisionLost:
      return "vision_lost";
    case RunEnd::kRobotFault:
      return "robot_fault";
    case RunEnd::kOverrunFault:
      return "overrun_fault";
    case RunEnd::kDriverFault:
      return "driver_fault";
  }
  return "unknown";
}

RunSummary run_sim(const AppConfig& c, const RunOptions& options) {
  SimSession session(c, options.initial, options.adapt_online);
  return session.run_pass(options);
}

void print_pass_line(std::ostream& os, std::size_t pass, const RunSummary& s) {
  const std::ios::fmtflags flags = os.flags();
  os << std::fixed << std::setprecision(3) << "pass " << pass << ": path error ";
  if (s.path_error_measured) {
    os << "mean " << s.mean_path_error_mm << " mm, max " << s.max_path_error_mm << " mm";
  } else {
    os << "not measured";
  }
  if (s.feedforward_adaptive) {
    double sum = 0.0;
    std::size_t n = 0;
    for (const adapt::FeedforwardWindow& w : s.feedforward_windows) {
      for (const double e : w.tracking_rms_rad) {
        sum += e * e;
        ++n;
      }
    }
    os << "; joint tracking RMS ";
    if (n > 0) {
      os << std::setprecision(1) << std::sqrt(sum / static_cast<double>(n)) * 1e6 << " urad";
    } else {
      os << "not measured (no adaptation window in this pass)";
    }
    os << "; feedforward model version " << s.feedforward_version << " (" << s.feedforward_published
       << " published, " << s.feedforward_stats.reverted << " reverted so far)";
  }
  os << "; end " << to_string(s.end) << "\n";
  os.flags(flags);
}

void print_summary_text(std::ostream& os, const RunSummary& s) {
  os << std::fixed << std::setprecision(3);
  os << "linetrack run (simulated cell, " << (s.realtime ? "wall clock" : "virtual clock") << ")\n";
  os << "  cycles            " << s.cycles << " (" << s.simulated_s << " s simulated, "
     << s.cycles_evaluated << " evaluated)\n";
  os << "  traverse          ";
  if (s.traverse_measured) {
    os << s.traverse_s << " s (mean " << s.mean_plan_speed_mps << " m/s, highest "
       << s.max_plan_speed_mps << " m/s)\n";
  } else {
    os << "not measured (the plan did not reach the path's end)\n";
  }
  os << "  feedforward       " << (s.feedforward ? "on" : "off") << "\n";
  if (s.path_error_measured) {
    os << "  path error        mean " << s.mean_path_error_mm << " mm, rms " << s.rms_path_error_mm
       << " mm, max " << s.max_path_error_mm << " mm\n";
  } else {
    os << "  path error        not measured (no truth for this camera)\n";
  }
  if (s.pixel_error_measured) {
    os << "  pixel error       mean " << s.mean_pixel_error_px << " px, max "
       << s.max_pixel_error_px << " px (middle row)\n";
  } else {
    os << "  pixel error       not measured\n";
  }
  os << "  frames            " << s.frames
     << " (taken 0/1/2/3+ steps after their trigger: " << s.frame_age_steps[0] << "/"
     << s.frame_age_steps[1] << "/" << s.frame_age_steps[2] << "/" << s.frame_age_steps[3]
     << "), longest gap " << s.max_frame_gap_cycles << " cycles, rows ok " << s.rows_ok
     << ", failed " << s.rows_failed;
  for (std::size_t i = 1; i < vision::kRowStatusCount; ++i) {
    if (s.row_status[i] > 0) {
      os << " " << vision::to_string(static_cast<vision::RowStatus>(i)) << "=" << s.row_status[i];
    }
  }
  os << "\n  setpoints limited " << s.setpoints_limited << ", IK failures " << s.ik_failures
     << ", limit violations seen by the robot "
     << s.sim.position_limit_violations + s.sim.velocity_limit_violations +
            s.sim.acceleration_limit_violations
     << "\n";
  if (s.adapting) {
    os << "  calibration       dk " << s.params.time_offset_s * 1e3 << " ms, dalpha "
       << s.params.optical_axis_rotation_rad * 1e3 << " mrad, dm " << s.params.scale_error << " ("
       << s.params_published << " published, " << s.records_dropped << " records dropped)\n";
  }
  if (s.feedforward_adaptive) {
    os << "  feedforward adapt model version " << s.feedforward_version << " ("
       << s.feedforward_published << " published this pass, " << s.feedforward_stats.reverted
       << " reverted" << (s.feedforward_failed ? ", FAILED: stopped" : "") << ")";
    if (!s.feedforward_windows.empty()) {
      auto mean = [](const adapt::FeedforwardWindow& w) {
        double m = 0.0;
        for (const double e : w.tracking_rms_rad) {
          m += e;
        }
        return m / static_cast<double>(w.tracking_rms_rad.size());
      };
      os << "; joint tracking RMS first window " << mean(s.feedforward_windows.front()) * 1e6
         << " urad, last " << mean(s.feedforward_windows.back()) * 1e6 << " urad";
    }
    os << "\n";
  }
  if (s.has_rotation) {
    os << "  rotation fit      " << s.rotation_equations << " equations, SE "
       << s.rotation_se_rad * 1e3 << " mrad; the bends point to dk "
       << s.rotation_time_offset_s * 1e3 << " +- " << s.rotation_se_time_offset_s * 1e3 << " ms\n";
  }
  os << "  speed             " << std::setprecision(1) << s.realtime_factor << "x real time ("
     << std::setprecision(3) << s.wall_s << " s wall)\n";
  if (s.vision_lost) {
    os << "  vision lost       at step " << s.vision_lost_step
       << ": no frame showed the line for longer than vision.max_missing_frames; controlled "
          "stop\n";
  }
  os << "  end               " << to_string(s.end);
  if (s.end_tick >= 0) {
    os << " at tick " << s.end_tick << ", then " << s.stop_cycles << " cycles of "
       << (s.end == RunEnd::kRobotFault ? "the drives' quick stop (the command braking too)"
                                        : "controlled stop");
  }
  os << "; last commanded joint speed " << std::setprecision(6) << s.last_command_speed_rad_s
     << std::setprecision(3) << " rad/s" << (s.end_at_rest ? ", at rest" : ", NOT at rest") << "\n";
  if (s.canopen) {
    const auto& c = *s.canopen;
    os << "  CANopen           " << c.cycles << " cycles, bad frames " << c.bad_frames
       << ", error frames " << c.error_frames << "\n";
    for (std::size_t j = 0; j < c.node.size(); ++j) {
      const auto& n = c.node[j];
      os << "    joint " << j + 1 << "         TPDO received " << n.tpdo_received << ", missed "
         << n.tpdo_missed << ", late " << n.tpdo_late << ", uncertain " << n.tpdo_uncertain
         << ", EMCY " << n.emcy << ", heartbeats " << n.heartbeats << "\n";
    }
    os << "  drives moved on   " << c.drives_moved_on
       << " cycles (after missed periods, continued from their state); setpoints late "
       << c.setpoints_late << ", withheld " << c.setpoints_withheld << ", rejected "
       << c.setpoints_rejected << "\n";
    os << "  robot fault       " << (s.robot_fault.empty() ? "none" : s.robot_fault) << "\n";
  }
  if (s.rsi) {
    print_rsi_text(os, *s.rsi);
  }
  if (s.camera) {
    const CameraSummary& c = *s.camera;
    const drivers::CameraStats& k = c.stats;
    os << "  camera            " << c.driver << " '" << c.device << "'"
       << (c.served == "gige"   ? " (the simulated cell served as a fake GigE Vision camera)"
           : c.served == "v4l2" ? " (the simulated cell written into a V4L2 output, looped back)"
                                : std::string())
       << (c.description.empty() ? "" : "\n    negotiated      " + c.description)
       << "\n    frames          " << k.frames << " complete, " << k.incomplete << " incomplete, "
       << k.timeouts << " timed out, " << k.dropped << " dropped, " << k.repeated << " repeated, "
       << k.overwritten << " overwritten, " << k.late << " late, " << k.skipped
       << " skipped by the frame counter, " << k.unstamped << " unstamped\n    packets         "
       << k.missing_packets << " missing, " << k.resent_packets << " resent; trigger ties redone "
       << k.trigger_resyncs << "\n    stamps          " << k.stamp_rejected
       << " frames not used (camera stamp further than camera.max_stamp_error_s from a trigger), "
          "largest error of a used frame "
       << std::setprecision(0) << static_cast<double>(k.max_stamp_error_ns) * 1e-3 << " us"
       << std::setprecision(3) << "\n";
    if (c.served == "gige") {
      os << "    served          " << c.served_frames << " frames rendered, " << c.served_blank
         << " blank, ";
      if (c.served_wired) {
        os << c.served_triggers << " edges on its trigger line (" << c.served_late
           << " exposures the readout fell behind on)";
      } else {
        os << k.triggers << " software triggers (" << k.triggers_skipped
           << " skipped: fired too late)";
      }
      os << ", injected GVSP loss " << std::defaultfloat << c.lost_ratio_injected << std::fixed
         << "\n    exposure        " << std::setprecision(0) << c.served_trigger_delay_mean_us
         << " us mean, " << c.served_trigger_delay_max_us
         << (c.served_wired ? " us max after the slot's trigger instant (truth: the pulse, the "
                              "edge's way and the camera's delay)"
                            : " us max after the slot's trigger instant (truth: the software "
                              "trigger's way)")
         << std::setprecision(3) << "\n";
    } else if (c.served == "v4l2") {
      os << "    served          " << c.served_frames << " frames written, " << c.served_blank
         << " blank, " << c.served_late << " slots missed by the writer\n";
    }
    if (c.pulse_tie) {
      const drivers::PulseTieStats& t = *c.pulse_tie;
      os << "    pulse tie       " << t.tied << " frames tied to the loop's trigger pulses ("
         << t.pulses << " pulses); not used: " << t.no_pulse << " without a pulse in the window, "
         << t.ambiguous << " ambiguous, " << t.pulse_taken << " whose pulse was taken, "
         << t.unstamped << " unstamped\n";
    }
    if (!c.served.empty()) {
      os << "    association     " << c.frames_misassociated
         << " frames exposed in another slot than the loop took them for, " << c.frames_untagged
         << " without the served tag\n";
    }
    if (c.driver == "aravis") {
      os << "    device clock    offset to CLOCK_MONOTONIC " << c.device_offset_ns << " ns (spread "
         << c.device_offset_spread_ns / 1000 << " us)\n";
    }
  }
  if (s.realtime) {
    auto line = [&](const char* name, const TimingReport& t) {
      os << "  " << name << std::setprecision(1) << "p50 " << t.p50_us << " us, p99 " << t.p99_us
         << " us, p99.9 " << t.p999_us << " us, max " << t.max_us << " us\n";
    };
    os << "  real time         " << (s.rt_ok ? "SCHED_FIFO + mlockall" : "NOT real-time: ")
       << (s.rt_ok ? "" : s.rt_problems) << (s.preempt_rt ? ", PREEMPT_RT kernel" : "") << "\n";
    line("wake-up latency   ", s.wakeup_latency);
    line("compute           ", s.compute);
    os << "  overruns          " << s.overruns << " (" << s.skipped_slots << " slots skipped)"
       << (s.end == RunEnd::kOverrunFault ? ", FAULT by the overrun policy" : "")
       << (s.stopped_by_signal ? ", stopped by signal (controlled stop)" : "") << "\n";
  }
}

void print_summary_json(std::ostream& os, const RunSummary& s) {
  nlohmann::json rows;
  for (std::size_t i = 0; i < vision::kRowStatusCount; ++i) {
    rows[std::string(vision::to_string(static_cast<vision::RowStatus>(i)))] = s.row_status[i];
  }
  // A figure that was not measured is null, never 0.
  const auto measured = [](bool m, double v) { return m ? nlohmann::json(v) : nlohmann::json(); };
  nlohmann::json j = {
      {"mean_path_error_mm", measured(s.path_error_measured, s.mean_path_error_mm)},
      {"max_path_error_mm", measured(s.path_error_measured, s.max_path_error_mm)},
      {"rms_path_error_mm", measured(s.path_error_measured, s.rms_path_error_mm)},
      {"mean_pixel_error_px", measured(s.pixel_error_measured, s.mean_pixel_error_px)},
      {"max_pixel_error_px", measured(s.pixel_error_measured, s.max_pixel_error_px)},
      {"cycles", s.cycles},
      {"cycles_evaluated", s.cycles_evaluated},
      {"traverse_s", measured(s.traverse_measured, s.traverse_s)},
      {"max_plan_speed_mps", s.max_plan_speed_mps},
      {"mean_plan_speed_mps", measured(s.traverse_measured, s.mean_plan_speed_mps)},
      {"simulated_s", s.simulated_s},
      {"wall_s", s.wall_s},
      {"realtime_factor", s.realtime_factor},
      {"feedforward", s.feedforward},
      {"frames", s.frames},
      {"frame_age_steps", s.frame_age_steps},
      {"max_frame_gap_cycles", s.max_frame_gap_cycles},
      {"rows_ok", s.rows_ok},
      {"rows_failed", s.rows_failed},
      {"row_status", rows},
      {"setpoints_limited", s.setpoints_limited},
      {"ik_failures", s.ik_failures},
      {"robot",
       {{"missing_setpoints", s.sim.missing_setpoints},
        {"reaction_extrapolated", s.sim.extrapolated_setpoints},
        {"reaction_braked", s.sim.braked_setpoints},
        {"position_limit_violations", s.sim.position_limit_violations},
        {"velocity_limit_violations", s.sim.velocity_limit_violations},
        {"acceleration_limit_violations", s.sim.acceleration_limit_violations}}},
  };
  if (s.adapting) {
    j["calibration"] = {{"time_offset_s", s.params.time_offset_s},
                        {"optical_axis_rotation_rad", s.params.optical_axis_rotation_rad},
                        {"scale_error", s.params.scale_error},
                        {"published", s.params_published},
                        {"records_dropped", s.records_dropped}};
  }
  if (s.feedforward_adaptive) {
    nlohmann::json verdicts = nlohmann::json::object();
    for (std::size_t v = 0; v < static_cast<std::size_t>(adapt::FeedforwardVerdict::kCount); ++v) {
      nlohmann::json per_joint = nlohmann::json::array();
      for (const auto& joint : s.feedforward_stats.verdicts) {
        per_joint.push_back(joint[v]);
      }
      verdicts[adapt::to_string(static_cast<adapt::FeedforwardVerdict>(v))] = per_joint;
    }
    nlohmann::json windows = nlohmann::json::array();
    for (const adapt::FeedforwardWindow& w : s.feedforward_windows) {
      windows.push_back({{"end_tick", w.end_tick},
                         {"model_version", w.model_version},
                         {"tracking_rms_rad", w.tracking_rms_rad},
                         {"residual_rms_rad", w.residual_rms_rad}});
    }
    j["feedforward_adaptation"] = {{"model_version", s.feedforward_version},
                                   {"published", s.feedforward_published},
                                   {"reverted", s.feedforward_stats.reverted},
                                   {"updates", s.feedforward_stats.updates},
                                   {"failed", s.feedforward_failed},
                                   {"verdicts", verdicts},
                                   {"windows", windows}};
  }
  if (s.has_rotation) {
    j["rotation_fit"] = {{"equations", s.rotation_equations},
                         {"se_rad", s.rotation_se_rad},
                         {"time_offset_s", s.rotation_time_offset_s},
                         {"se_time_offset_s", s.rotation_se_time_offset_s}};
  }
  j["end"] = {{"reason", to_string(s.end)},
              {"last_command_speed_rad_s", s.last_command_speed_rad_s},
              {"tick", s.end_tick},
              {"stop_cycles", s.stop_cycles},
              {"at_rest", s.end_at_rest}};
  j["fault"] = s.fault;
  j["vision_lost"] = s.vision_lost;
  j["vision_lost_step"] = s.vision_lost_step;
  j["frames_dropped_injected"] = s.sim.frames_dropped;
  j["frames_unknown_pose"] = s.sim.frames_unknown_pose;
  if (s.trigger) {
    const drivers::TriggerStats& t = *s.trigger;
    j["trigger"] = {{"pulses", t.pulses},
                    {"late_pulses", t.late_pulses},
                    {"strobe_edges", t.edges},
                    {"associated", t.associated},
                    {"missing_edges", t.missing_edges},
                    {"extra_edges", t.extra_edges},
                    {"dropped", t.dropped},
                    {"frames_exposed", s.sim.frames_triggered},
                    {"frames_overwritten", s.sim.frames_overwritten},
                    {"frames_misassociated", s.trigger_frames_misassociated},
                    {"frames_not_judged", s.trigger_frames_not_judged}};
  }
  if (s.canopen) {
    nlohmann::json nodes = nlohmann::json::array();
    for (const auto& n : s.canopen->node) {
      nodes.push_back({{"tpdo_received", n.tpdo_received},
                       {"tpdo_missed", n.tpdo_missed},
                       {"tpdo_late", n.tpdo_late},
                       {"tpdo_uncertain", n.tpdo_uncertain},
                       {"emcy", n.emcy},
                       {"last_emcy_code", n.last_emcy_code},
                       {"heartbeats", n.heartbeats}});
    }
    j["canopen"] = {{"cycles", s.canopen->cycles},
                    {"bad_frames", s.canopen->bad_frames},
                    {"error_frames", s.canopen->error_frames},
                    {"fault", drivers::canopen::to_string(s.canopen->fault)},
                    {"fault_joint", s.canopen->fault_joint},
                    {"fault_text", s.robot_fault},
                    {"drives_moved_on", s.canopen->drives_moved_on},
                    {"setpoints_late", s.canopen->setpoints_late},
                    {"setpoints_withheld", s.canopen->setpoints_withheld},
                    {"setpoints_rejected", s.canopen->setpoints_rejected},
                    {"nodes", nodes}};
  }
  if (s.rsi) {
    j["rsi"] = rsi_json(*s.rsi);
  }
  if (s.camera) {
    const CameraSummary& c = *s.camera;
    const drivers::CameraStats& k = c.stats;
    j["camera"] = {{"driver", c.driver},
                   {"device", c.device},
                   {"description", c.description},
                   {"skipped", k.skipped},
                   {"unstamped", k.unstamped},
                   {"served_late", c.served_late},
                   {"served_wired", c.served_wired},
                   {"served_triggers", c.served_triggers},
                   {"frames", k.frames},
                   {"incomplete", k.incomplete},
                   {"timeouts", k.timeouts},
                   {"dropped", k.dropped},
                   {"repeated", k.repeated},
                   {"overwritten", k.overwritten},
                   {"late", k.late},
                   {"missing_packets", k.missing_packets},
                   {"resent_packets", k.resent_packets},
                   {"trigger_records_lost", k.trigger_records_lost},
                   {"trigger_resyncs", k.trigger_resyncs},
                   {"triggers_skipped", k.triggers_skipped},
                   {"stamp_rejected", k.stamp_rejected},
                   {"max_stamp_error_ns", k.max_stamp_error_ns},
                   {"device_offset_ns", c.device_offset_ns},
                   {"device_offset_spread_ns", c.device_offset_spread_ns},
                   {"served", c.served},
                   {"lost_ratio_injected", c.lost_ratio_injected},
                   {"served_frames", c.served_frames},
                   {"served_blank", c.served_blank},
                   {"served_trigger_delay_mean_us", c.served_trigger_delay_mean_us},
                   {"served_trigger_delay_max_us", c.served_trigger_delay_max_us},
                   {"served_readout_delay_mean_us", c.served_readout_delay_mean_us},
                   {"served_readout_delay_max_us", c.served_readout_delay_max_us},
                   {"frames_misassociated", c.frames_misassociated},
                   {"frames_untagged", c.frames_untagged},
                   {"triggers", k.triggers}};
    if (c.pulse_tie) {
      const drivers::PulseTieStats& t = *c.pulse_tie;
      j["camera"]["pulse_tie"] = {{"pulses", t.pulses},
                                  {"tied", t.tied},
                                  {"no_pulse", t.no_pulse},
                                  {"ambiguous", t.ambiguous},
                                  {"pulse_taken", t.pulse_taken},
                                  {"unstamped", t.unstamped},
                                  {"max_error_ns", t.max_error_ns}};
    }
  }
  if (s.realtime) {
    auto t = [](const TimingReport& r) {
      return nlohmann::json{
          {"p50", r.p50_us}, {"p99", r.p99_us}, {"p999", r.p999_us}, {"max", r.max_us}};
    };
    j["timing"] = {{"wakeup_latency_us", t(s.wakeup_latency)},
                   {"compute_us", t(s.compute)},
                   {"overruns", s.overruns},
                   {"skipped_slots", s.skipped_slots},
                   {"realtime", s.rt_ok},
                   {"preempt_rt", s.preempt_rt},
                   {"problems", s.rt_problems}};
    if (s.rsi) {
      j["timing"]["robot_clock"] = rsi_timing_json(*s.rsi);
    }
    j["stopped_by_signal"] = s.stopped_by_signal;
    j["robot_moved_on"] = s.robot_moved_on;
  }
  os << j.dump() << "\n";
}

}  // namespace linetrack::firmware
