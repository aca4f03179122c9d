#pragma once
// Private to firmware/: the RSI part of the JSON summary.
#include <nlohmann/json.hpp>

#include "linetrack/firmware/sim_job.hpp"

namespace linetrack::firmware {
nlohmann::json rsi_json(const RsiSummary& r);
/// The robot-clocked figures of `timing`.
nlohmann::json rsi_timing_json(const RsiSummary& r);
}  // namespace linetrack::firmware
