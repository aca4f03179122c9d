#pragma once
// The commands' use of the cell's state (calibration_state.hpp): the run starts from the stored
// calibration and stores what it learned; `linetrack calibration show|reset`.

#include <ostream>
#include <string>

#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/sim_job.hpp"
#include "linetrack/firmware/sim_session.hpp"

namespace linetrack::firmware {

/// state.load_calibration: the stored set (a note on @p err which one, or that there is none
/// yet). Throws ConfigError when it was learned for another cell or arm.
control::CalibrationParams initial_calibration(const AppConfig& config, std::ostream& err);
/// state.save_calibration after `run --adapt`: the rotation the adaptation accepted (none
/// accepted, a faulted run: nothing stored). Says on @p out what it stored.
void store_run_calibration(const AppConfig& config, const RunSummary& summary,
                           const std::string& command, std::ostream& out);
/// state.save_calibration after `calibrate`: the accepted time offset and scale error.
void store_calibrate_result(const AppConfig& config, const CalibrationResult& result,
                            const std::string& command, std::ostream& out);
/// `linetrack calibration show|reset`; returns the exit code.
int calibration_command(const std::string& action, const AppConfig& config, bool json,
                        std::ostream& out);

}  // namespace linetrack::firmware
