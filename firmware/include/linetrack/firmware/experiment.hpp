#pragma once
/// @file
/// `linetrack calibrate` output and `linetrack experiment table1`: the paper's Table 1 (the five
/// adaptation configurations plus the perfectly calibrated reference) on one line, seed and
/// noise, each row evaluated after its adaptation has converged.

#include <atomic>
#include <ostream>
#include <string>
#include <vector>

#include "linetrack/firmware/sim_job.hpp"
#include "linetrack/firmware/sim_session.hpp"

namespace linetrack::firmware {

/// The calibration a test-motion result gives (dk and dm; dalpha stays nominal).
control::CalibrationParams calibration_params(const CalibrationResult& r);
/// Extra lines for the calibration file (standard errors, excitation, frames).
std::vector<std::string> calibration_lines(const CalibrationResult& r);
void print_calibration(bool json, std::ostream& os, const CalibrationResult& r,
                       const AppConfig& config);

struct Table1Row {
  std::string key;    ///< none, time_scale, orientation, all, time_orientation, perfect
  std::string label;  ///< as in the paper
  bool adapt_time = false;
  bool adapt_scale = false;
  bool adapt_rotation = false;
  double paper_pixel_px = 0.0;  ///< the paper's figures (0: no such row in the paper)
  double paper_pixel_max_px = 0.0;
  double paper_path_mm = 0.0;
  RunSummary summary;  ///< the evaluation pass
  control::CalibrationParams estimated;
  std::size_t passes = 1;  ///< passes along the path until converged, plus the evaluation pass
  bool converged = true;
};

struct Table1 {
  std::vector<Table1Row> rows;
  drivers::sim::SimTruth truth;
  CalibrationResult calibration;
  std::string convergence;  ///< the rule, in words
  std::string out_dir;
  /// Through an external robot (robot.interface rsi), in real time: what ran on it.
  bool external = false;
  std::string robot_interface;         ///< "rsi"
  std::size_t passes_run = 0;          ///< along the path, every row's
  std::size_t moves_back = 0;          ///< to the start pose between passes
  std::int64_t cycles = 0;             ///< of the test motion and the passes
  std::uint64_t limit_violations = 0;  ///< of the loop's setpoints, as the cell judged them
  std::uint64_t setpoints_limited = 0;
};

struct RobotLink;

/// Runs the experiment and writes DIR/table1.md, DIR/table1.csv and DIR/figure4.png. On the
/// simulated cell's virtual clock, or, with @p link's external robot, in real time through it
/// (clocked by it): the arm goes back to where it stood at the start before every pass, and
/// @p stop (a signal) brakes it to rest and ends the experiment with TaskError.
Table1 run_table1(const AppConfig& config, const std::string& out_dir, RobotLink* link = nullptr,
                  const std::atomic<bool>* stop = nullptr);
void print_table1_text(std::ostream& os, const Table1& t);
/// @p rsi: the RSI session's figures when the experiment ran over it (null: none).
void print_table1_json(std::ostream& os, const Table1& t, const RsiSummary* rsi = nullptr);

}  // namespace linetrack::firmware
