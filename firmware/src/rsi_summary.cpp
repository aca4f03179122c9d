// The RSI part of a run's summary: text and JSON (the robot-clocked figures of `timing`).
#include "rsi_summary.hpp"

#include <cmath>
#include <iomanip>
#include <nlohmann/json.hpp>

#include "linetrack/firmware/sim_job.hpp"

namespace linetrack::firmware {
namespace {
nlohmann::json number_or_null(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json();
}
}  // namespace

RsiSummary make_rsi_summary(const drivers::rsi::RsiRobot& robot, std::uint64_t cycles_without) {
  RsiSummary r;
  r.mode = drivers::rsi::to_string(robot.config().mode);
  r.stats = robot.stats();
  r.latency_p50_us = r.stats.latency_percentile_us(0.5);
  r.latency_p99_us = r.stats.latency_percentile_us(0.99);
  r.latency_p999_us = r.stats.latency_percentile_us(0.999);
  r.latency_max_us = static_cast<double>(r.stats.latency_max.count()) * 1e-3;
  r.drift_known = robot.ipoc_clock().drift_known();
  r.drift_ppm = robot.ipoc_clock().drift_ppm();
  r.jitter_mean_us = robot.ipoc_clock().jitter_mean_ns() * 1e-3;
  r.jitter_max_us = static_cast<double>(robot.ipoc_clock().jitter_max().count()) * 1e-3;
  r.source_misses = cycles_without;
  r.fault = robot.fault_text();
  return r;
}

void print_rsi_text(std::ostream& os, const RsiSummary& r) {
  const drivers::rsi::RsiStats& k = r.stats;
  os << "  RSI               " << r.mode << " corrections: " << k.packets << " robot packets, "
     << k.replies << " replies (" << k.late_replies << " late), " << k.stale
     << " stale packets not answered (a newer one was in hand)\n"
     << "    robot packets   missing " << k.missing << " (most in a row "
     << k.max_consecutive_missing << "), lost " << k.lost << ", late " << k.late_packets << " ("
     << k.late_extrapolated << " answered by continuing the controller's setpoint)"
     << ", duplicated " << k.duplicated << ", reordered " << k.reordered << ", malformed "
     << k.malformed << ", oversize " << k.oversize << ", foreign " << k.foreign
     << ", irregular IPOC " << k.irregular_ipoc << "\n"
     << "    replies         unanswered " << k.unanswered << ", refused setpoints "
     << k.refused_setpoints << ", controller holds " << k.controller_holds
     << "; the robot's Delay count " << k.robot_delay << "\n";
  os << std::setprecision(4) << "    receive->reply  p50 " << r.latency_p50_us << " us, p99 "
     << r.latency_p99_us << " us, p99.9 " << r.latency_p999_us << " us, max " << r.latency_max_us
     << " us\n    IPOC clock      drift ";
  if (r.drift_known) {
    os << r.drift_ppm << " ppm";
  } else {
    os << "not measured (under two windows of packets)";
  }
  os << ", jitter mean " << r.jitter_mean_us << " us, max " << r.jitter_max_us << " us\n"
     << std::setprecision(3);
  if (k.malformed > 0) {
    os << "    last refusal    " << drivers::rsi::to_string(k.last_scan_error.result) << " "
       << k.last_scan_error.name() << " at byte " << k.last_scan_error.offset << "\n";
  }
  os << "  robot fault       " << (r.fault.empty() ? "none" : r.fault) << "\n";
}

nlohmann::json rsi_json(const RsiSummary& r) {
  const drivers::rsi::RsiStats& k = r.stats;
  return {{"mode", r.mode},
          {"packets", k.packets},
          {"replies", k.replies},
          {"late_replies", k.late_replies},
          {"stale_packets", k.stale},
          {"missing", k.missing},
          {"max_consecutive_missing", k.max_consecutive_missing},
          {"lost", k.lost},
          {"late_packets", k.late_packets},
          {"late_extrapolated", k.late_extrapolated},
          {"duplicated", k.duplicated},
          {"reordered", k.reordered},
          {"malformed", k.malformed},
          {"oversize", k.oversize},
          {"foreign", k.foreign},
          {"irregular_ipoc", k.irregular_ipoc},
          {"unanswered", k.unanswered},
          {"refused_setpoints", k.refused_setpoints},
          {"controller_holds", k.controller_holds},
          {"robot_delay", k.robot_delay},
          {"stopped_by_missing", k.stopped_by_missing},
          {"loop_cycles_without_packet", r.source_misses},
          {"fault_text", r.fault}};
}

nlohmann::json rsi_timing_json(const RsiSummary& r) {
  return {{"receive_to_reply_us",
           {{"p50", number_or_null(r.latency_p50_us)},
            {"p99", number_or_null(r.latency_p99_us)},
            {"p999", number_or_null(r.latency_p999_us)},
            {"max", r.latency_max_us}}},
          {"late_replies", r.stats.late_replies},
          {"missing_packets", r.stats.missing},
          {"bad_packets", r.stats.malformed + r.stats.oversize + r.stats.foreign},
          {"robot_delay", r.stats.robot_delay},
          {"ipoc_drift_ppm", r.drift_known ? nlohmann::json(r.drift_ppm) : nlohmann::json()},
          {"ipoc_jitter_mean_us", r.jitter_mean_us},
          {"ipoc_jitter_max_us", r.jitter_max_us}};
}

}  // namespace linetrack::firmware
