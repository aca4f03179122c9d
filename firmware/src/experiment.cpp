#include "linetrack/firmware/experiment.hpp"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <sstream>

#include "linetrack/firmware/progress.hpp"
#include "rsi_summary.hpp"
#include "table1_runner.hpp"

namespace linetrack::firmware {
namespace {

/// Plots the middle-row control error over time without and with compensation (paper fig. 4).
constexpr const char* kFigure4Script = R"PY(
import csv, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
def load(path):
    t, e = [], []
    with open(path) as f:
        for row in csv.DictReader(f):
            if row["pixel_error_px"] not in ("nan", ""):
                t.append(float(row["t_s"])); e.append(float(row["pixel_error_px"]))
    return t, e
t0, e0 = load(sys.argv[1]); t1, e1 = load(sys.argv[2])
plt.figure(figsize=(8, 3.5))
plt.plot(t0, e0, "r-", label="without compensation")
plt.plot(t1, e1, "b--", label="with compensation (time offset, scale, orientation)")
plt.axhline(0.0, color="0.6", lw=0.5)
plt.xlabel("t [s]"); plt.ylabel("control error, middle row [px]")
plt.title(sys.argv[4]); plt.legend(loc="best"); plt.grid(alpha=0.3); plt.tight_layout()
plt.savefig(sys.argv[3], dpi=120)
)PY";

std::string quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'') {
      out += "'\\''";
    } else {
      out += c;
    }
  }
  return out + "'";
}

std::string external_text(const Table1& t) {
  std::ostringstream os;
  os << "Through robot.interface " << t.robot_interface
     << " in real time (clocked by the robot; the simulated cell's camera renders from the joints "
        "it reports): "
     << t.passes_run << " passes along the path, " << t.moves_back
     << " moves back to the start pose, " << t.cycles << " cycles, " << t.limit_violations
     << " limit violations of the loop's setpoints (" << t.setpoints_limited
     << " setpoints limited).";
  return os.str();
}

/// null for a figure that was not measured (no truth for the camera).
nlohmann::json measured(bool is_measured, double value) {
  return is_measured ? nlohmann::json(value) : nlohmann::json(nullptr);
}

nlohmann::json estimate_json(double estimated, double truth) {
  return {{"estimated", estimated}, {"true", truth}};
}

}  // namespace

control::CalibrationParams calibration_params(const CalibrationResult& r) {
  control::CalibrationParams p;
  p.time_offset_s = r.estimate.time_offset_s;
  p.scale_error = r.estimate.scale_error;
  p.version = 1;
  return p;
}

std::vector<std::string> calibration_lines(const CalibrationResult& r) {
  std::ostringstream os;
  os << std::setprecision(9);
  std::vector<std::string> lines;
  auto add = [&](const std::string& k, double v) {
    os.str("");
    os << k << ": " << v;
    lines.push_back(os.str());
  };
  add("dk_steps", r.estimate.dk_steps);
  add("se_time_offset_s", r.estimate.se_time_offset_s);
  add("se_scale_error", r.estimate.se_scale_error);
  add("residual_rms_m", r.estimate.residual_rms_m);
  add("condition", r.estimate.condition);
  add("frames", static_cast<double>(r.estimate.frames));
  lines.push_back(std::string("accepted: ") + (r.estimate.accepted ? "true" : "false"));
  return lines;
}

void print_calibration(bool json, std::ostream& os, const CalibrationResult& r,
                       const AppConfig& config) {
  const auto& e = r.estimate;
  const double t = static_cast<double>(config.cycle.period.count()) * 1e-9;
  if (json) {
    const nlohmann::json j = {
        {"dk_steps", e.dk_steps},
        {"time_offset_s", e.time_offset_s},
        {"se_time_offset_s", e.se_time_offset_s},
        {"scale_error", e.scale_error},
        {"se_scale_error", e.se_scale_error},
        {"residual_rms_m", e.residual_rms_m},
        {"condition", e.condition},
        {"frames", e.frames},
        {"accepted", e.accepted},
        {"reason", e.reason},
        {"truth",
         {{"time_offset_s", r.truth.time_offset_s}, {"scale_error", r.truth.scale_error}}}};
    os << j.dump() << "\n";
    return;
  }
  os << std::setprecision(6);
  os << "test motion: " << e.frames << " frames, residual RMS " << e.residual_rms_m * 1e3
     << " mm, condition " << e.condition << "\n";
  os << "  time offset dk = " << e.dk_steps << " steps = " << e.time_offset_s * 1e3 << " ms"
     << "  (standard error " << e.se_time_offset_s * 1e3 << " ms; period " << t * 1e3 << " ms)\n";
  os << "  scale error dm = " << e.scale_error << "  (standard error " << e.se_scale_error << ")\n";
  os << "  simulated truth: " << r.truth.time_offset_s * 1e3 << " ms, " << r.truth.scale_error
     << "\n";
  os << "  " << (e.accepted ? "accepted" : "NOT accepted: " + e.reason) << "\n";
}

Table1 run_table1(const AppConfig& config, const std::string& out_dir, RobotLink* link,
                  const std::atomic<bool>* stop) {
  std::filesystem::create_directories(out_dir);
  Table1 t;
  t.out_dir = out_dir;
  t.truth = config.sim.truth;
  Table1Runner runner(config, link, stop);
  t.calibration = runner.calibrate();
  if (!t.calibration.estimate.accepted) {
    throw TaskError("the test motion's estimate was not accepted: " +
                    t.calibration.estimate.reason);
  }
  std::ostringstream rule;
  rule << "rows that adapt the orientation repeat the pass along the path, the adaptation carried "
          "over, until the estimate is accepted and changed by less than "
       << config.adapt.rotation_change_rad * 1e3 << " mrad over a pass (at most "
       << config.adapt.max_passes
       << " passes); every row is then evaluated on one more pass with image and encoder noise "
          "from a held-out seed (the adaptation keeps running)";
  t.convergence = rule.str();

  t.rows = {
      {"none", "none", false, false, false, 1.7, 4.8, 0.68, {}, {}, 1, true},
      {"time_scale", "time offset and scale", true, true, false, 1.2, 2.2, 0.50, {}, {}, 1, true},
      {"orientation", "orientation", false, false, true, 1.3, 4.5, 0.53, {}, {}, 1, true},
      {"all",
       "time offset, scale and orientation",
       true,
       true,
       true,
       0.4,
       1.5,
       0.20,
       {},
       {},
       1,
       true},
      {"time_orientation",
       "time offset and orientation",
       true,
       false,
       true,
       0.5,
       2.2,
       0.23,
       {},
       {},
       1,
       true},
      {"perfect",
       "perfect calibration (reference)",
       false,
       false,
       false,
       0.0,
       0.0,
       0.0,
       {},
       {},
       1,
       true},
  };
  Progress progress("experiment table1");
  std::size_t row_index = 0;
  for (Table1Row& row : t.rows) {
    ++row_index;
    auto show = [&](const std::string& what) {
      progress.update(static_cast<double>(row_index - 1), static_cast<double>(t.rows.size()),
                      "row " + std::to_string(row_index) + " of " + std::to_string(t.rows.size()) +
                          " (" + row.key + "): " + what);
    };
    show("starting");
    control::CalibrationParams init;
    if (row.key == "perfect") {
      init.time_offset_s = t.truth.time_offset_s;
      init.scale_error = t.truth.scale_error;
      init.optical_axis_rotation_rad = t.truth.optical_axis_rotation_rad;
    } else {
      init.time_offset_s = row.adapt_time ? t.calibration.estimate.time_offset_s : 0.0;
      init.scale_error = row.adapt_scale ? t.calibration.estimate.scale_error : 0.0;
    }
    init.version = 1;
    std::string csv_file;
    if (row.key == "none" || row.key == "all") {
      csv_file = (std::filesystem::path(out_dir) / ("figure4_" + row.key + ".csv")).string();
    }
    const std::unique_ptr<SimSession> owned = runner.session(init, row.adapt_rotation);
    SimSession& session = *owned;
    if (row.adapt_rotation) {
      row.converged = false;
      double previous = init.optical_axis_rotation_rad;
      std::size_t p = 0;
      while (p < config.adapt.max_passes) {
        show("adaptation pass " + std::to_string(p + 1));
        (void)runner.pass(session, "");
        ++p;
        const auto est = session.rotation();
        const double now = session.params().optical_axis_rotation_rad;
        if (est && est->accepted && std::abs(now - previous) < config.adapt.rotation_change_rad) {
          row.converged = true;
          break;
        }
        previous = now;
      }
      row.passes = p + 1;
    }
    // The evaluation pass sees noise the adaptation never saw (a held-out seed): the converged
    // parameters are judged out of sample.
    session.reseed(config.sim.seed + 1000003);
    show("evaluation pass");
    row.summary = runner.pass(session, csv_file);
    row.estimated = row.summary.params;
  }

  runner.report(t);

  // table1.md and table1.csv
  std::ofstream md(std::filesystem::path(out_dir) / "table1.md");
  std::ofstream csv(std::filesystem::path(out_dir) / "table1.csv");
  md << "# Table 1: mean deviations while following the line at "
     << config.cycle.reference.speed_mps << " m/s\n\n"
     << "Config `" << config.file << "`, loop period "
     << static_cast<double>(config.cycle.period.count()) * 1e-6 << " ms, seed " << config.sim.seed
     << ". Simulated truth: time offset " << t.truth.time_offset_s * 1e3 << " ms, rotation "
     << t.truth.optical_axis_rotation_rad * 1e3 << " mrad, scale error " << t.truth.scale_error
     << ". Maximum pixel error in brackets.\n\n"
     << "| adaptation | pixel error | path error | paper: pixel error | paper: path error | "
        "estimated dk | estimated dalpha | estimated dm | passes |\n"
     << "|---|---|---|---|---|---|---|---|---|\n";
  csv << "key,label,mean_pixel_error_px,max_pixel_error_px,mean_path_error_mm,paper_pixel_error_px,"
         "paper_max_pixel_error_px,paper_path_error_mm,time_offset_s,optical_axis_rotation_rad,"
         "scale_error,passes,converged\n";
  md << std::fixed;
  for (const Table1Row& r : t.rows) {
    md << "| " << r.label << " | ";
    if (r.summary.pixel_error_measured) {
      md << std::setprecision(2) << r.summary.mean_pixel_error_px << " px ("
         << r.summary.max_pixel_error_px << " px) | ";
    } else {
      md << "not measured | ";
    }
    if (r.summary.path_error_measured) {
      md << std::setprecision(3) << r.summary.mean_path_error_mm << " mm | ";
    } else {
      md << "not measured | ";
    }
    if (r.paper_path_mm > 0.0) {
      md << std::setprecision(1) << r.paper_pixel_px << " px (" << r.paper_pixel_max_px << " px) | "
         << std::setprecision(2) << r.paper_path_mm << " mm | ";
    } else {
      md << "- | - | ";
    }
    md << std::setprecision(2) << r.estimated.time_offset_s * 1e3 << " ms | "
       << r.estimated.optical_axis_rotation_rad * 1e3 << " mrad | " << std::setprecision(5)
       << r.estimated.scale_error << " | " << r.passes << (r.converged ? "" : " (not converged)")
       << " |\n";
    csv << std::setprecision(9) << r.key << ",\"" << r.label << "\","
        << r.summary.mean_pixel_error_px << "," << r.summary.max_pixel_error_px << ","
        << r.summary.mean_path_error_mm << "," << r.paper_pixel_px << "," << r.paper_pixel_max_px
        << "," << r.paper_path_mm << "," << r.estimated.time_offset_s << ","
        << r.estimated.optical_axis_rotation_rad << "," << r.estimated.scale_error << ","
        << r.passes << "," << (r.converged ? 1 : 0) << "\n";
  }
  md << "\nTest motion (paper sec. 2.1): " << t.calibration.estimate.frames
     << " frames, dk = " << std::setprecision(3) << t.calibration.estimate.dk_steps << " steps ("
     << std::setprecision(3) << t.calibration.estimate.time_offset_s * 1e3 << " ms, standard error "
     << t.calibration.estimate.se_time_offset_s * 1e3 << " ms), dm = " << std::setprecision(5)
     << t.calibration.estimate.scale_error << " (standard error "
     << t.calibration.estimate.se_scale_error << ").\n\nConvergence: " << t.convergence << ".\n";
  if (t.external) {
    md << "\n" << external_text(t) << "\n";
  }
  md.close();
  csv.close();

  // figure4.png from the evaluation passes of "none" and "all".
  const std::filesystem::path dir(out_dir);
  const std::string script = (dir / "figure4.py").string();
  std::ofstream(script) << kFigure4Script;
  std::ostringstream title;
  title << "middle-row control error at " << config.cycle.reference.speed_mps << " m/s";
  const std::string cmd = "/usr/bin/python3 " + quote(script) + " " +
                          quote((dir / "figure4_none.csv").string()) + " " +
                          quote((dir / "figure4_all.csv").string()) + " " +
                          quote((dir / "figure4.png").string()) + " " + quote(title.str());
  if (std::system(cmd.c_str()) != 0) {
    throw TaskError("could not plot " + (dir / "figure4.png").string() +
                    " (needs Debian's python3-matplotlib; scripts/setup.sh installs it)");
  }
  return t;
}

void print_table1_text(std::ostream& os, const Table1& t) {
  os << std::fixed;
  os << "Table 1 (simulated truth: " << std::setprecision(1) << t.truth.time_offset_s * 1e3
     << " ms, " << t.truth.optical_axis_rotation_rad * 1e3 << " mrad, scale "
     << std::setprecision(4) << t.truth.scale_error << ")\n";
  os << "  adaptation                            pixel error       path error   | paper\n";
  for (const Table1Row& r : t.rows) {
    os << "  " << std::left << std::setw(36) << r.label << std::right;
    if (r.summary.pixel_error_measured) {
      os << std::setprecision(2) << std::setw(6) << r.summary.mean_pixel_error_px << " px ("
         << std::setw(5) << r.summary.max_pixel_error_px << ")  ";
    } else {
      os << "    not measured  ";
    }
    if (r.summary.path_error_measured) {
      os << std::setprecision(3) << std::setw(7) << r.summary.mean_path_error_mm << " mm  | ";
    } else {
      os << "not measured | ";
    }
    if (r.paper_path_mm > 0.0) {
      os << std::setprecision(1) << r.paper_pixel_px << " px (" << r.paper_pixel_max_px << ")  "
         << std::setprecision(2) << r.paper_path_mm << " mm";
    } else {
      os << "-";
    }
    os << (r.converged ? "" : "   (not converged)") << "\n";
  }
  if (t.external) {
    os << "  " << external_text(t) << "\n";
  }
  os << "  estimates (dk, dalpha, dm) of the 'all' row: ";
  for (const Table1Row& r : t.rows) {
    if (r.key == "all") {
      os << std::setprecision(3) << r.estimated.time_offset_s * 1e3 << " ms, "
         << r.estimated.optical_axis_rotation_rad * 1e3 << " mrad, " << std::setprecision(5)
         << r.estimated.scale_error << " after " << r.passes << " passes\n";
    }
  }
}

void print_table1_json(std::ostream& os, const Table1& t, const RsiSummary* rsi) {
  nlohmann::json j;
  if (t.external) {
    j["through_robot"] = {{"interface", t.robot_interface},
                          {"passes", t.passes_run},
                          {"moves_back", t.moves_back},
                          {"cycles", t.cycles},
                          {"limit_violations", t.limit_violations},
                          {"setpoints_limited", t.setpoints_limited}};
  }
  if (rsi != nullptr) {
    j["rsi"] = rsi_json(*rsi);
  }
  for (const Table1Row& r : t.rows) {
    j[r.key] = {
        {"label", r.label},
        {"mean_pixel_error_px",
         measured(r.summary.pixel_error_measured, r.summary.mean_pixel_error_px)},
        {"max_pixel_error_px",
         measured(r.summary.pixel_error_measured, r.summary.max_pixel_error_px)},
        {"mean_path_error_mm",
         measured(r.summary.path_error_measured, r.summary.mean_path_error_mm)},
        {"passes", r.passes},
        {"converged", r.converged},
        // The robot held (a late reply) or its packet did not come, in the evaluation pass.
        {"robot_disturbed_cycles", r.summary.robot_moved_on + r.summary.cycles_without_robot},
        {"estimates",
         {{"time_offset_s", estimate_json(r.estimated.time_offset_s, t.truth.time_offset_s)},
          {"optical_axis_rotation_rad",
           estimate_json(r.estimated.optical_axis_rotation_rad, t.truth.optical_axis_rotation_rad)},
          {"scale_error", estimate_json(r.estimated.scale_error, t.truth.scale_error)}}},
    };
    if (r.paper_path_mm > 0.0) {
      j[r.key]["paper"] = {{"mean_pixel_error_px", r.paper_pixel_px},
                           {"max_pixel_error_px", r.paper_pixel_max_px},
                           {"mean_path_error_mm", r.paper_path_mm}};
    }
  }
  os << j.dump() << "\n";
}

}  // namespace linetrack::firmware
