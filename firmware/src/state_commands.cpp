#include "state_commands.hpp"

#include <iomanip>
#include <nlohmann/json.hpp>

#include "linetrack/firmware/calibration_state.hpp"

namespace linetrack::firmware {

control::CalibrationParams initial_calibration(const AppConfig& config, std::ostream& err) {
  if (!config.state.load_calibration) {
    return {};
  }
  const std::optional<StoredCalibration> s = read_stored_calibration(config);
  if (!s) {
    err << "linetrack: no stored calibration for cell " << cell_name(config) << " in "
        << config.state.dir << " yet: starting from the nominal one\n";
    return {};
  }
  const control::CalibrationParams p = s->params();
  err << "linetrack: starting from the stored calibration " << calibration_state_path(config)
      << ": time offset " << p.time_offset_s << " s, scale error " << p.scale_error << ", rotation "
      << p.optical_axis_rotation_rad << " rad\n";
  return p;
}

void store_run_calibration(const AppConfig& config, const RunSummary& summary,
                           const std::string& command, std::ostream& out) {
  if (config.state.dir.empty() || !config.state.save_calibration || !summary.adapting) {
    return;
  }
  if (summary.fault || summary.vision_lost || summary.params_published == 0 ||
      !summary.has_rotation) {
    out << "state: nothing stored (the adaptation accepted no rotation in this run)\n";
    return;
  }
  StoredCalibration s = stored_or_new(config);
  s.optical_axis_rotation_rad.present = true;
  s.optical_axis_rotation_rad.value = summary.params.optical_axis_rotation_rad;
  s.optical_axis_rotation_rad.se = summary.rotation_se_rad;
  s.optical_axis_rotation_rad.written_utc = utc_now();
  s.optical_axis_rotation_rad.source = command;
  write_stored_calibration(config, s);
  out << "state: stored rotation " << std::setprecision(6)
      << summary.params.optical_axis_rotation_rad << " rad (se " << summary.rotation_se_rad
      << ") in " << calibration_state_path(config).string() << "\n";
}

void store_calibrate_result(const AppConfig& config, const CalibrationResult& result,
                            const std::string& command, std::ostream& out) {
  if (config.state.dir.empty() || !config.state.save_calibration || !result.estimate.accepted) {
    return;
  }
  StoredCalibration s = stored_or_new(config);
  const std::string now = utc_now();
  s.time_offset_s = {true, result.estimate.time_offset_s, result.estimate.se_time_offset_s, now,
                     command};
  s.scale_error = {true, result.estimate.scale_error, result.estimate.se_scale_error, now, command};
  write_stored_calibration(config, s);
  out << "state: stored time offset and scale error in " << calibration_state_path(config).string()
      << "\n";
}

int calibration_command(const std::string& action, const AppConfig& config, bool json,
                        std::ostream& out) {
  const std::filesystem::path path = calibration_state_path(config);
  if (action == "reset") {
    const bool had = reset_stored_calibration(config);
    out << (had ? "removed " : "nothing stored: ") << path.string() << "\n";
    return 0;
  }
  const std::optional<StoredCalibration> s = read_stored_calibration(config);
  const auto param_json = [](const StoredParameter& p) {
    return p.present ? nlohmann::json{{"value", p.value},
                                      {"se", p.se},
                                      {"written_utc", p.written_utc},
                                      {"source", p.source}}
                     : nlohmann::json(nullptr);
  };
  if (json) {
    nlohmann::json j;
    j["file"] = path.string();
    j["cell"] = cell_name(config);
    j["fingerprint"] = nominal_fingerprint(config);
    j["stored"] = s.has_value();
    if (s) {
      j["time_offset_s"] = param_json(s->time_offset_s);
      j["scale_error"] = param_json(s->scale_error);
      j["optical_axis_rotation_rad"] = param_json(s->optical_axis_rotation_rad);
    }
    out << j.dump() << "\n";
    return 0;
  }
  out << "cell " << cell_name(config) << " (fingerprint " << nominal_fingerprint(config)
      << "): " << path.string() << "\n";
  if (!s) {
    out << "  nothing stored: runs start from the nominal calibration\n";
    return 0;
  }
  const auto line = [&](const char* name, const char* unit, const StoredParameter& p) {
    out << "  " << std::left << std::setw(26) << name;
    if (!p.present) {
      out << "not learned (nominal 0)\n";
      return;
    }
    out << std::setprecision(6) << p.value << " " << unit << " (se " << p.se << ") "
        << p.written_utc << " by " << p.source << "\n";
  };
  line("time_offset_s", "s", s->time_offset_s);
  line("scale_error", "", s->scale_error);
  line("optical_axis_rotation_rad", "rad", s->optical_axis_rotation_rad);
  return 0;
}

}  // namespace linetrack::firmware
