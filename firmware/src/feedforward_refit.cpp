#include "linetrack/firmware/feedforward_refit.hpp"

#include <yaml-cpp/yaml.h>

#include <chrono>
#include <cmath>
#include <limits>

#include "linetrack/firmware/config_reader.hpp"
#include "linetrack/firmware/recording_reader.hpp"
#include "linetrack/firmware/sim_session.hpp"

namespace linetrack::firmware {
namespace {

using Normals = std::array<control::FeedforwardNormal, control::kJoints>;

/// The loop period a recording was made with: its feedforward attachment's, else its config's.
double recorded_period_s(const RecordingInfo& info) {
  for (const std::string* text : {&info.feedforward_yaml, &info.config_yaml}) {
    if (text->empty()) {
      continue;
    }
    const YAML::Node root = YAML::Load(*text);
    const YAML::Node p =
        text == &info.feedforward_yaml ? root["period_s"] : root["loop"]["period_s"];
    if (p && p.IsScalar()) {
      return p.as<double>();
    }
  }
  return std::numeric_limits<double>::quiet_NaN();
}

/// One recording's commands and joint samples, in cycle order, with the adaptive feedforward's
/// evidence rule: a pair counts where the robot took every command in turn (the same run, the
/// next tick, no hold) and sent a joint sample. The recording has no plan step; a robot that
/// held or sent nothing is there as the cycle's event.
void read_run(const std::string& file, const AppConfig& config,
              std::vector<control::JointVector>& u, std::vector<control::JointVector>& y,
              std::vector<std::uint8_t>& usable) {
  RecordingReader reader(file);
  const double period_s = recorded_period_s(reader.info());
  const double want_s = static_cast<double>(config.cycle.period.count()) * 1e-9;
  if (!(std::abs(period_s - want_s) <= 1e-12)) {
    throw ConfigError(file + ": recorded with a loop period of " + std::to_string(period_s) +
                      " s, loop.period_s of " + config.file + " is " + std::to_string(want_s) +
                      " s (a model is for one period)");
  }
  ReadCycle c;
  std::int64_t last_tick = std::numeric_limits<std::int64_t>::min();
  std::uint32_t run_id = 0;
  while (reader.next(c)) {
    const rt::CycleRecord& r = c.rec.out;
    bool held = false;
    for (std::size_t e = 0; e < c.rec.events; ++e) {
      const LoopEventKind k = c.rec.event[e].kind;
      held = held || k == LoopEventKind::kHold || k == LoopEventKind::kRobotHeld ||
             k == LoopEventKind::kRobotSilent;
    }
    const bool ok = r.robot_status == drivers::DriverStatus::kOk && r.run_id == run_id &&
                    r.tick == last_tick + 1 && !held;
    run_id = r.run_id;
    last_tick = r.tick;
    u.push_back(r.q_command);
    y.push_back(r.q_measured);
    usable.push_back(ok ? 1 : 0);
  }
}

void add(Normals& sum, const Normals& n) {
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    if (sum[j].rows == 0 && sum[j].ata.size() == 0) {
      sum[j] = n[j];
      continue;
    }
    sum[j].ata += n[j].ata;
    sum[j].atb += n[j].atb;
    sum[j].btb += n[j].btb;
    sum[j].rows += n[j].rows;
  }
}

control::FeedforwardModel fit(const control::FeedforwardModel& prior, const Normals& n,
                              double weight) {
  control::FeedforwardModel m = prior;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    m = control::refine_feedforward_joint(m, j, n[j], weight);
  }
  return m;
}

}  // namespace

RefitResult refit_feedforward(const AppConfig& config, const std::vector<std::string>& files) {
  if (files.empty()) {
    throw ConfigError("identify --from-recording: no recording given");
  }
  const auto& id = config.identify;
  control::FeedforwardModel prior = load_feedforward(config, FeedforwardUse::kPrior);
  if (prior.future_taps != id.future_taps || prior.past_taps != id.past_taps ||
      (prior.cross_taps != id.cross_taps && prior.cross_taps != 0)) {
    throw ConfigError(
        config.feedforward_file + ": the model has " + std::to_string(prior.future_taps) +
        " future, " + std::to_string(prior.past_taps) + " past and " +
        std::to_string(prior.cross_taps) + " cross taps, identify.* of " + config.file + " ask " +
        std::to_string(id.future_taps) + ", " + std::to_string(id.past_taps) + " and " +
        std::to_string(id.cross_taps) + " (identify the multisine with these taps first)");
  }
  // A model per joint as the prior of a coupled one: its weights kept, the coupling from zero.
  prior.cross_taps = id.cross_taps;
  RefitResult result;
  Normals all{};
  Normals but_last{};
  Normals last{};
  for (std::size_t f = 0; f < files.size(); ++f) {
    std::vector<control::JointVector> u;
    std::vector<control::JointVector> y;
    std::vector<std::uint8_t> usable;
    read_run(files[f], config, u, y, usable);
    const Normals n = control::feedforward_normal_equations(u, y, id.future_taps, id.past_taps,
                                                            id.cross_taps, usable);
    result.files.push_back({files[f], u.size(), n[0].rows});
    add(all, n);
    if (f + 1 < files.size()) {
      add(but_last, n);
    } else {
      last = n;
    }
  }
  const std::size_t weights =
      control::feedforward_joint_weights(id.future_taps, id.past_taps, id.cross_taps);
  if (all[0].rows < 10 * (weights + 1)) {
    throw TaskError("identify --from-recording: " + std::to_string(all[0].rows) +
                    " usable rows in the recordings, the taps need at least " +
                    std::to_string(10 * (weights + 1)) + "; nothing written");
  }
  result.model = fit(prior, all, id.prior_weight);
  result.model.samples = all[0].rows;
  result.model.version = 0;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  result.held_out = files.size() >= 2 && but_last[0].rows >= 10 * (weights + 1);
  const control::FeedforwardModel without_last =
      result.held_out ? fit(prior, but_last, id.prior_weight) : prior;
  for (std::size_t j = 0; j < control::kJoints; ++j) {
    result.prior_rms_rad[j] = control::feedforward_residual_rms(prior, j, all[j]);
    result.refit_rms_rad[j] = control::feedforward_residual_rms(result.model, j, all[j]);
    result.held_prior_rms_rad[j] =
        result.held_out ? control::feedforward_residual_rms(prior, j, last[j]) : nan;
    result.held_refit_rms_rad[j] =
        result.held_out ? control::feedforward_residual_rms(without_last, j, last[j]) : nan;
  }
  return result;
}

}  // namespace linetrack::firmware
