#include "linetrack/firmware/app_config.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <numbers>
#include <set>
#include <sstream>

#include "app_schema.hpp"

namespace linetrack::firmware {

AppConfig load_app_config(const std::string& file, const std::vector<std::string>& overrides) {
  std::map<std::string, std::string> origins;
  const YAML::Node root = load_yaml_with_overrides(file, overrides, origins);
  ConfigReader recorder(file, root, origins, false);
  (void)read_schema(recorder);
  recorder.check_unknown_keys();
  ConfigReader reader(file, root, origins, true);
  AppConfig c = read_schema(reader);
  c.file = file;
  check_consistency(reader, c);
  const std::filesystem::path ff(c.feedforward_file);
  c.feedforward_file =
      ff.is_absolute() ? ff.string() : (std::filesystem::path(file).parent_path() / ff).string();
  return c;
}

std::vector<ConfigKey> config_schema(const std::string& file) {
  std::map<std::string, std::string> origins;
  const YAML::Node root = load_yaml_with_overrides(file, {}, origins);
  ConfigReader recorder(file, root, origins, false);
  (void)read_schema(recorder);
  return recorder.keys();
}

control::JointVector start_joints(const AppConfig& config) {
  const control::ArmKinematics kin(config.cycle.dh);
  const control::ReferencePath path(config.cycle.reference);
  const control::CameraModule camera(kin, config.cycle.mount, config.cycle.reference.work_frame);
  control::UpperLevel upper(path, camera, config.cycle.upper, config.cycle.period);
  upper.reset_rt(0.0);
  control::JointVector q;
  if (kin.inverse_nearest_rt(upper.desired_flange_rt(0), config.home_joints, config.cycle.limits,
                             q) != control::IkResult::kOk) {
    throw ConfigError(
        config.file +
        ": inconsistent value 'cell.reference.start_m': the start pose of the "
        "reference path is not reachable within the joint limits from robot.home_joints_rad");
  }
  return q;
}

control::FeedforwardModel load_feedforward(const AppConfig& config, FeedforwardUse use) {
  if (!config.cycle.feedforward_enabled) {
    return {};  // not used: a model identified for another period need not be replaced
  }
  const std::string& file = config.feedforward_file;
  std::map<std::string, std::string> none;
  const YAML::Node root = load_yaml_with_overrides(file, {}, none);
  control::FeedforwardModel m;
  auto read = [&](ConfigReader& r) {
    const double period_s = r.number("period_s", kPositive);
    m.period = to_ns(period_s);
    m.future_taps = static_cast<std::size_t>(
        r.integer("future_taps", 1, static_cast<std::int64_t>(control::kMaxFutureTaps)));
    m.past_taps = static_cast<std::size_t>(
        r.integer("past_taps", 0, static_cast<std::int64_t>(control::kMaxPastTaps)));
    // Absent: a model per joint (files written before the coupled model).
    m.cross_taps = static_cast<std::size_t>(
        r.integer("cross_taps", 0,
                  static_cast<std::int64_t>(std::min(control::kMaxCrossTaps, m.future_taps)), 0));
    m.samples = static_cast<std::size_t>(
        r.integer("samples", 0, std::numeric_limits<std::int64_t>::max(), 0));
    (void)r.string("source", std::string());
    for (std::size_t j = 0; j < 6; ++j) {
      const std::string p = "joint" + std::to_string(j + 1);
      const auto f = r.numbers(p + ".future", m.future_taps, kAny);
      const auto pa =
          m.past_taps > 0 ? r.numbers(p + ".past", m.past_taps, kAny) : std::vector<double>{};
      // The other joints' windows in ascending joint order, C future then P past taps each.
      const auto cr = m.cross_taps > 0
                          ? r.numbers(p + ".cross", 5 * (m.cross_taps + m.past_taps), kAny)
                          : std::vector<double>{};
      m.fit_rms_rad[j] = r.number(p + ".fit_rms_rad", kNonNegative, 0.0);
      if (cr.size() == 5 * (m.cross_taps + m.past_taps)) {  // else the reader said why
        control::set_cross_weights(m, j, cr);
      }
      for (std::size_t i = 0; i < f.size() && i < control::kMaxFutureTaps; ++i) {
        m.future[j][i] = f[i];
      }
      for (std::size_t i = 0; i < pa.size() && i < control::kMaxPastTaps; ++i) {
        m.past[j][i] = pa[i];
      }
    }
    return r.strict();
  };
  ConfigReader recorder(file, root, none, false);
  read(recorder);
  recorder.check_unknown_keys();
  ConfigReader reader(file, root, none, true);
  read(reader);
  if (m.period != config.cycle.period) {
    reader.inconsistent("period_s", "identified for another loop period than loop.period_s of " +
                                        config.file + " (run `linetrack identify` again)");
  }
  if (use == FeedforwardUse::kLoop) {
    // The config's figures taken from identify.* before the model is read: time scaling's
    // look-ahead and speed cap keep the feedforward's future taps in view, the adaptive
    // feedforward's windows must overdetermine the model's weights. A model of other taps would
    // run outside them, unnoticed.
    const auto& id = config.identify;
    const bool adapt = config.adapt.feedforward.enabled;
    if ((config.cycle.time_scaling || adapt) && m.future_taps != id.future_taps) {
      reader.inconsistent(
          "future_taps",
          std::to_string(m.future_taps) + " future taps, identify.future_taps of " + config.file +
              " is " + std::to_string(id.future_taps) + " (" +
              (adapt ? "the adaptive feedforward's windows are" : "time scaling's look-ahead is") +
              " sized from it: --set identify.future_taps=" + std::to_string(m.future_taps) + ")");
    }
    if (adapt && (m.past_taps != id.past_taps || m.cross_taps != id.cross_taps)) {
      reader.inconsistent(m.past_taps != id.past_taps ? "past_taps" : "cross_taps",
                          std::to_string(m.past_taps) + " past and " +
                              std::to_string(m.cross_taps) + " cross taps, identify.* of " +
                              config.file + " ask " + std::to_string(id.past_taps) + " and " +
                              std::to_string(id.cross_taps) +
                              " (the adaptive feedforward's windows are sized from them: --set "
                              "identify.past_taps=" +
                              std::to_string(m.past_taps) +
                              " --set identify.cross_taps=" + std::to_string(m.cross_taps) + ")");
    }
  }
  return m;
}

control::CalibrationParams load_calibration(const std::string& file) {
  std::map<std::string, std::string> none;
  const YAML::Node root = load_yaml_with_overrides(file, {}, none);
  control::CalibrationParams p;
  auto read = [&](ConfigReader& r) {
    p.time_offset_s = r.number("time_offset_s", {-0.5, 0.5});
    p.scale_error = r.number("scale_error", {-0.5, 0.5});
    p.optical_axis_rotation_rad = r.number("optical_axis_rotation_rad", {-0.5, 0.5});
    for (const char* k : {"dk_steps", "se_time_offset_s", "se_scale_error", "residual_rms_m",
                          "condition", "frames"}) {
      (void)r.number(k, {}, 0.0);
    }
    (void)r.boolean("accepted", true);
    (void)r.string("source", std::string());
  };
  ConfigReader recorder(file, root, none, false);
  read(recorder);
  recorder.check_unknown_keys();
  ConfigReader reader(file, root, none, true);
  read(reader);
  p.version = 1;
  return p;
}

void save_calibration(const std::string& file, const control::CalibrationParams& params,
                      const std::vector<std::string>& extra) {
  std::ostringstream os;
  os << std::setprecision(17) << "# Calibration written by `linetrack calibrate`.\n"
     << "time_offset_s: " << params.time_offset_s << "\n"
     << "scale_error: " << params.scale_error << "\n"
     << "optical_axis_rotation_rad: " << params.optical_axis_rotation_rad << "\n";
  for (const std::string& line : extra) {
    os << line << "\n";
  }
  const std::string tmp = file + ".tmp";
  {
    std::ofstream out(tmp);
    if (!out) {
      throw std::runtime_error(file + ": cannot write");
    }
    out << os.str();
  }
  std::filesystem::rename(tmp, file);
}

void save_feedforward(const std::string& file, const control::FeedforwardModel& model,
                      const std::string& comment) {
  std::ostringstream os;
  os << std::setprecision(17);
  os << "# Feedforward (\"ideal robot\") identified by `linetrack identify`.\n# " << comment
     << "\n";
  os << "period_s: " << static_cast<double>(model.period.count()) * 1e-9 << "\n";
  os << "future_taps: " << model.future_taps << "\n";
  os << "past_taps: " << model.past_taps << "\n";
  if (model.cross_taps > 0) {
    os << "cross_taps: " << model.cross_taps << "\n";
  }
  os << "samples: " << model.samples << "\n";
  for (std::size_t j = 0; j < 6; ++j) {
    os << "joint" << j + 1 << ":\n  future: [";
    for (std::size_t i = 0; i < model.future_taps; ++i) {
      os << (i ? ", " : "") << model.future[j][i];
    }
    os << "]\n";
    if (model.past_taps > 0) {
      os << "  past: [";
      for (std::size_t i = 0; i < model.past_taps; ++i) {
        os << (i ? ", " : "") << model.past[j][i];
      }
      os << "]\n";
    }
    if (model.cross_taps > 0) {
      os << "  cross: [";
      const std::vector<double> cross = control::cross_weights(model, j);
      for (std::size_t i = 0; i < cross.size(); ++i) {
        os << (i ? ", " : "") << cross[i];
      }
      os << "]\n";
    }
    os << "  fit_rms_rad: " << model.fit_rms_rad[j] << "\n";
  }
  const std::string tmp = file + ".tmp";
  {
    std::ofstream out(tmp);
    if (!out) {
      throw std::runtime_error(file + ": cannot write");
    }
    out << os.str();
  }
  std::filesystem::rename(tmp, file);  // never leave a half-written model behind
}

}  // namespace linetrack::firmware
