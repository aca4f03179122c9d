#include "linetrack/firmware/replay.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <bit>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <sstream>

#include "linetrack/drivers/replay.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/config_reader.hpp"
#include "linetrack/firmware/progress.hpp"
#include "linetrack/firmware/recording_reader.hpp"

namespace linetrack::firmware {
namespace {

/// The recorded config files in a private temporary directory, removed again.
class TempDir {
 public:
  TempDir() {
    std::string tmpl =
        (std::filesystem::temp_directory_path() / "linetrack-replay-XXXXXX").string();
    if (::mkdtemp(tmpl.data()) == nullptr) {
      throw std::runtime_error("cannot create a temporary directory for the recorded config");
    }
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  [[nodiscard]] const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

void write_file(const std::filesystem::path& p, const std::string& text) {
  std::ofstream out(p, std::ios::binary);
  out << text;
  if (!out) {
    throw std::runtime_error(p.string() + ": cannot write");
  }
}

std::string show(double v) {
  std::ostringstream os;
  os << std::setprecision(17) << v << " (0x" << std::hex << std::bit_cast<std::uint64_t>(v) << ")";
  return os.str();
}

struct Diff {
  std::optional<ReplayDifference> first;
  std::int64_t tick = 0;
  template <class T>
  void same(const char* field, const T& recorded, const T& replayed) {
    if (first) {
      return;
    }
    bool equal = false;
    if constexpr (std::is_same_v<T, double>) {
      equal = std::bit_cast<std::uint64_t>(recorded) == std::bit_cast<std::uint64_t>(replayed);
    } else {
      equal = recorded == replayed;
    }
    if (!equal) {
      ReplayDifference d;
      d.tick = tick;
      d.field = field;
      if constexpr (std::is_same_v<T, double>) {
        d.recorded = show(recorded);
        d.replayed = show(replayed);
      } else {
        d.recorded = std::to_string(static_cast<long long>(recorded));
        d.replayed = std::to_string(static_cast<long long>(replayed));
      }
      first = d;
    }
  }
  void joints(const std::string& name, const control::JointVector& a,
              const control::JointVector& b) {
    for (Eigen::Index j = 0; j < 6; ++j) {
      same((name + "[" + std::to_string(j) + "]").c_str(), a[j], b[j]);
    }
  }
};

std::optional<ReplayDifference> compare(const rt::CycleRecord& a, const rt::CycleRecord& b,
                                        const drivers::JointSetpoint& sa,
                                        const drivers::JointSetpoint& sb) {
  Diff d;
  d.tick = a.tick;
  d.same("stamp_ns", a.stamp.count(), b.stamp.count());
  d.same("robot_status", static_cast<int>(a.robot_status), static_cast<int>(b.robot_status));
  d.joints("q_measured", a.q_measured, b.q_measured);
  d.joints("q_desired", a.q_desired, b.q_desired);
  d.joints("q_command", a.q_command, b.q_command);
  for (std::size_t j = 0; j < 6; ++j) {
    d.same(("setpoint[" + std::to_string(j) + "]").c_str(), sa.position[j], sb.position[j]);
  }
  d.same("setpoint.stamp_ns", sa.stamp.count(), sb.stamp.count());
  d.same("motion", static_cast<int>(a.motion), static_cast<int>(b.motion));
  d.same("run_id", a.run_id, b.run_id);
  d.same("frame", a.frame, b.frame);
  d.same("frame_id", a.frame_id, b.frame_id);
  d.same("frame_step", a.frame_step, b.frame_step);
  d.same("trigger_stamp_ns", a.trigger_stamp.count(), b.trigger_stamp.count());
  d.same("rows.count", a.rows.count, b.rows.count);
  for (std::size_t i = 0; i < std::min(a.rows.count, b.rows.count); ++i) {
    const std::string k = "[" + std::to_string(i) + "]";
    d.same(("rows.xi" + k).c_str(), a.rows.xi[i], b.rows.xi[i]);
    d.same(("rows.eta" + k).c_str(), a.rows.eta[i], b.rows.eta[i]);
    d.same(("rows.valid" + k).c_str(), a.rows.valid[i], b.rows.valid[i]);
  }
  d.same("rows_ok", a.rows_ok, b.rows_ok);
  d.same("rows_failed", a.rows_failed, b.rows_failed);
  for (std::size_t i = 0; i < a.row_status.size(); ++i) {
    d.same(("row_status[" + std::to_string(i) + "]").c_str(), a.row_status[i], b.row_status[i]);
  }
  d.same("measured_pixel_error_px", a.measured_pixel_error_px, b.measured_pixel_error_px);
  d.same("limits.position", a.limits.position, b.limits.position);
  d.same("limits.velocity", a.limits.velocity, b.limits.velocity);
  d.same("limits.acceleration", a.limits.acceleration, b.limits.acceleration);
  d.same("limits.non_finite", a.limits.non_finite, b.limits.non_finite);
  d.same("ik_failed", a.ik_failed, b.ik_failed);
  d.same("params_version", a.params_version, b.params_version);
  return d.first;
}

}  // namespace

std::uint64_t peak_rss_bytes() noexcept {
  rusage u{};
  if (::getrusage(RUSAGE_SELF, &u) != 0) {
    return 0;
  }
  return static_cast<std::uint64_t>(u.ru_maxrss) * 1024U;  // Linux: kilobytes
}

ReplaySummary replay(const std::string& file, const ReplayOptions& options) {
  // Every figure counts the whole command from here: opening, reading and decoding included.
  const auto t0 = std::chrono::steady_clock::now();
  RecordingReader recording(file);
  const RecordingInfo& info = recording.info();
  ReplaySummary s;
  s.file = file;
  s.recorded_build = info.build_version;
  s.same_build = info.build_version == build_version();
  s.checked = options.check;
  AppConfig config;
  {
    TempDir dir;
    write_file(dir.path() / "config.yaml", info.config_yaml);
    write_file(dir.path() / "feedforward.yaml", info.feedforward_yaml);
    std::vector<std::string> overrides = info.overrides;
    overrides.emplace_back("control.feedforward_file=feedforward.yaml");
    // The recorded inputs stand in for the robot: its interface's own files (the RSI ethernet
    // file, on the cell) are neither needed nor there where a recording is replayed.
    overrides.emplace_back("robot.interface=sim");
    // The arm is not simulated in a replay (its joints are the recorded ones): the rigid-body
    // model's file, beside the recorded config, is not needed.
    overrides.emplace_back("sim.robot.model=linear");
    overrides.insert(overrides.end(), options.overrides.begin(), options.overrides.end());
    config = load_app_config((dir.path() / "config.yaml").string(), overrides);
    config.cycle.feedforward = load_feedforward(config);
    config.file = file + " (recorded config.yaml)";
  }
  drivers::ReplayRobot robot;
  drivers::ReplayCamera camera;
  rt::Cycle cycle(config.cycle, rt::CycleDrivers{robot, camera});
  double sum_pixel = 0.0;
  std::uint64_t n_pixel = 0;
  double sum_change = 0.0;
  std::uint64_t n_change = 0;
  Progress progress("replay " + file, options.progress && ::isatty(STDERR_FILENO) == 1);
  const double mb = 1.0 / (1024.0 * 1024.0);
  ReadCycle c;
  std::uint64_t cycles_dropped_seen = 0;
  while (recording.next(c)) {
    if (c.frame_pixels_missing()) {
      ++s.frames_without_pixels;
    }
    if (!s.inputs_incomplete_from_tick) {
      if (c.cycles_dropped_before > cycles_dropped_seen) {
        s.inputs_incomplete_from_tick = c.rec.tick;
        s.inputs_incomplete_reason = std::to_string(c.cycles_dropped_before - cycles_dropped_seen) +
                                     " cycle(s) before it dropped by the recorder";
      } else if (c.frame_pixels_missing()) {
        s.inputs_incomplete_from_tick = c.rec.tick;
        s.inputs_incomplete_reason = "its frame's pixels not recorded (frame " +
                                     std::to_string(c.rec.io.frame.info.frame_id) +
                                     ", the recorder's frame ring was full)";
      }
    }
    cycles_dropped_seen = std::max(cycles_dropped_seen, c.cycles_dropped_before);
    if (options.cycle_hook != nullptr) {
      options.cycle_hook(true);
    }
    for (std::size_t i = 0; i < c.rec.events; ++i) {
      const LoopEvent& e = c.rec.event[i];
      switch (e.kind) {
        case LoopEventKind::kStart:
          cycle.start_rt(e.q, std::chrono::nanoseconds(e.epoch_ns));
          break;
        case LoopEventKind::kHold:
          cycle.hold_rt(e.q);
          break;
        case LoopEventKind::kRobotHeld:
          // The event's epoch field carries the held time (skipped slots x period).
          cycle.robot_held_rt(std::chrono::nanoseconds(e.epoch_ns) / cycle.setup().period);
          break;
        case LoopEventKind::kTrack:
          cycle.track_rt();
          break;
        case LoopEventKind::kRobotSilent:
          cycle.robot_silent_rt();
          break;
      }
    }
    robot.set_next_rt(c.rec.io);
    camera.set_next_rt(
        c.rec.io.frame,
        c.image ? std::span<const std::uint8_t>(c.pixels) : std::span<const std::uint8_t>(),
        info.full_frames);
    if (c.rec.feedforward_changed) {
      // The adaptive feedforward's model the loop took at this tick (the adaptation itself is
      // not rerun: on the wall clock its publications land where the thread's timing put them).
      control::FeedforwardModel m = cycle.feedforward();
      const control::FeedforwardModel& r = c.rec.feedforward;
      if (r.future_taps != m.future_taps || r.past_taps != m.past_taps ||
          r.cross_taps != m.cross_taps) {
        std::ostringstream e;
        e << file << ": /loop/feedforward at tick " << c.rec.tick << ": " << r.future_taps << " + "
          << r.past_taps << " + " << r.cross_taps
          << " cross taps, the recorded feedforward.yaml has " << m.future_taps << " + "
          << m.past_taps << " + " << m.cross_taps;
        throw std::runtime_error(e.str());
      }
      m.future = r.future;
      m.past = r.past;
      m.cross = r.cross;
      m.version = r.version;
      cycle.use_feedforward_rt(m);
    }
    const rt::CycleRecord out = cycle.step_rt(c.rec.tick, c.rec.params);
    if (options.cycle_hook != nullptr) {
      options.cycle_hook(false);
    }
    ++s.cycles;
    s.frames += out.frame ? 1 : 0;
    s.rows_ok += out.rows_ok;
    s.rows_failed += out.rows_failed;
    s.setpoints_limited += out.limits.any() ? 1 : 0;
    s.ik_failures += out.ik_failed ? 1 : 0;
    if (std::isfinite(out.measured_pixel_error_px)) {
      sum_pixel += std::abs(out.measured_pixel_error_px);
      ++n_pixel;
      s.max_measured_pixel_error_px =
          std::max(s.max_measured_pixel_error_px, std::abs(out.measured_pixel_error_px));
    }
    if (c.have_out) {
      const double change = (out.q_command - c.rec.out.q_command).cwiseAbs().maxCoeff();
      s.max_command_change_rad = std::max(s.max_command_change_rad, change);
      sum_change += change;
      ++n_change;
    }
    if (options.check && s.inputs_incomplete_from_tick) {
      ++s.unchecked_cycles;
    } else if (options.check) {
      ++s.checked_cycles;
      std::optional<ReplayDifference> d;
      if (!c.have_out) {
        d = ReplayDifference{c.rec.tick, "/loop/cycle", "missing", "present"};
      } else {
        d = compare(c.rec.out, out, c.rec.io.setpoint, robot.sent_setpoint());
      }
      if (d) {
        ++s.differing_cycles;
        if (!s.first_difference) {
          s.first_difference = d;
        }
      }
    }
    if ((s.cycles & 255U) == 0 && progress.enabled()) {
      const auto& m = recording.mcap();
      std::ostringstream detail;
      detail << std::fixed << std::setprecision(0) << static_cast<double>(m.position()) * mb
             << " of " << static_cast<double>(m.size()) * mb << " MB, " << s.cycles << " cycles";
      progress.update(static_cast<double>(m.position()), static_cast<double>(m.size()),
                      detail.str());
    }
  }
  s.recorded_cycles_dropped = recording.cycles_dropped();
  s.recorded_frames_dropped = recording.frames_dropped();
  s.reader_high_water_bytes = recording.mcap().buffered_high_water();
  s.file_bytes = recording.mcap().size();
  s.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  s.rows_missing = camera.rows_missing();
  s.mean_measured_pixel_error_px = n_pixel > 0 ? sum_pixel / static_cast<double>(n_pixel) : 0.0;
  s.mean_command_change_rad = n_change > 0 ? sum_change / static_cast<double>(n_change) : 0.0;
  s.simulated_s =
      static_cast<double>(s.cycles) * static_cast<double>(config.cycle.period.count()) * 1e-9;
  s.realtime_factor = s.wall_s > 0.0 ? s.simulated_s / s.wall_s : 0.0;
  s.peak_rss_bytes = peak_rss_bytes();
  return s;
}

void print_replay_text(std::ostream& os, const ReplaySummary& s) {
  os << std::setprecision(6);
  os << "linetrack replay " << s.file << " (recorded by linetrack " << s.recorded_build
     << (s.same_build ? ", this build" : ", ANOTHER build: bit-exactness not expected") << ")\n";
  os << "  cycles            " << s.cycles << " (" << s.simulated_s << " s), frames " << s.frames
     << ", rows ok " << s.rows_ok << ", failed " << s.rows_failed << ", not recorded "
     << s.rows_missing << "\n";
  os << "  measured pixel    mean " << s.mean_measured_pixel_error_px << " px, max "
     << s.max_measured_pixel_error_px << " px (middle row, from the images)\n";
  os << "  setpoints limited " << s.setpoints_limited << ", IK failures " << s.ik_failures << "\n";
  os << "  command change    max " << s.max_command_change_rad << " rad, mean "
     << s.mean_command_change_rad << " rad (replayed - recorded)\n";
  os << "  recorder drops    " << s.recorded_cycles_dropped << " cycles, "
     << s.recorded_frames_dropped << " frames while recording; " << s.frames_without_pixels
     << " frames replayed without their pixels\n";
  if (s.inputs_incomplete_from_tick) {
    os << "  inputs            INCOMPLETE from tick " << *s.inputs_incomplete_from_tick << ": "
       << s.inputs_incomplete_reason << "\n";
  }
  if (s.checked) {
    if (s.first_difference) {
      const ReplayDifference& d = *s.first_difference;
      os << "  check             FAILED: " << s.differing_cycles << " of " << s.checked_cycles
         << " checked cycles differ; first at tick " << d.tick << ", " << d.field << ": recorded "
         << d.recorded << ", replayed " << d.replayed << "\n";
    } else if (s.unchecked_cycles > 0) {
      os << "  check             PARTIAL: every output of the first " << s.checked_cycles
         << " cycles equals the recording; the last " << s.unchecked_cycles
         << " not checked (their inputs are incomplete, see above)\n";
    } else {
      os << "  check             bit-identical: every output of all " << s.cycles
         << " cycles equals the recording\n";
    }
  }
  os << "  speed             " << std::setprecision(1) << std::fixed << s.realtime_factor
     << "x real time (" << std::setprecision(3) << s.wall_s
     << " s wall, the whole replay: reading, decoding, the cycles, the check)\n";
  os << "  memory            peak " << std::setprecision(1)
     << static_cast<double>(s.peak_rss_bytes) / (1024.0 * 1024.0) << " MB resident (process), "
     << static_cast<double>(s.reader_high_water_bytes) / (1024.0 * 1024.0)
     << " MB buffered by the reader at most, file "
     << static_cast<double>(s.file_bytes) / (1024.0 * 1024.0) << " MB\n";
}

void print_replay_json(std::ostream& os, const ReplaySummary& s) {
  nlohmann::json j = {{"file", s.file},
                      {"recorded_build", s.recorded_build},
                      {"same_build", s.same_build},
                      {"cycles", s.cycles},
                      {"frames", s.frames},
                      {"rows_ok", s.rows_ok},
                      {"rows_failed", s.rows_failed},
                      {"rows_missing", s.rows_missing},
                      {"setpoints_limited", s.setpoints_limited},
                      {"ik_failures", s.ik_failures},
                      {"mean_measured_pixel_error_px", s.mean_measured_pixel_error_px},
                      {"max_measured_pixel_error_px", s.max_measured_pixel_error_px},
                      {"max_command_change_rad", s.max_command_change_rad},
                      {"mean_command_change_rad", s.mean_command_change_rad},
                      {"recorded_cycles_dropped", s.recorded_cycles_dropped},
                      {"recorded_frames_dropped", s.recorded_frames_dropped},
                      {"frames_without_pixels", s.frames_without_pixels},
                      {"wall_s", s.wall_s},
                      {"peak_rss_bytes", s.peak_rss_bytes},
                      {"reader_high_water_bytes", s.reader_high_water_bytes},
                      {"file_bytes", s.file_bytes},
                      {"realtime_factor", s.realtime_factor}};
  if (s.inputs_incomplete_from_tick) {
    j["inputs_incomplete"] = {{"from_tick", *s.inputs_incomplete_from_tick},
                              {"reason", s.inputs_incomplete_reason}};
  }
  if (s.checked) {
    // identical: no checked cycle differs; complete: every cycle was checked.
    j["check"] = {{"identical", !s.first_difference.has_value()},
                  {"complete", s.unchecked_cycles == 0},
                  {"checked_cycles", s.checked_cycles},
                  {"unchecked_cycles", s.unchecked_cycles},
                  {"differing_cycles", s.differing_cycles}};
    if (s.first_difference) {
      j["check"]["first_difference"] = {{"tick", s.first_difference->tick},
                                        {"field", s.first_difference->field},
                                        {"recorded", s.first_difference->recorded},
                                        {"replayed", s.first_difference->replayed}};
    }
  }
  os << j.dump() << "\n";
}

}  // namespace linetrack::firmware
