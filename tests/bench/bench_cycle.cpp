// Whole-cycle compute time (vision + both control levels, simulated drivers excluded): the
// closed loop is run once on the simulated cell while every driver input is recorded (joint
// samples, full frames); the same cycle is then fed the recordings from memory and timed.
// Prints median, p99, p99.9 and max, and the ratio to a 4 ms period. Not a test: no assertions.
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/rt/cycle.hpp"

using namespace linetrack;

namespace {

struct Recorded {
  drivers::JointSample sample;
  bool frame = false;
  drivers::FrameInfo info;
  std::vector<std::uint8_t> pixels;
};

/// Robot and camera that hand out recorded inputs; setpoints are accepted and dropped.
class Playback final : public drivers::RobotInterface, public drivers::Camera {
 public:
  explicit Playback(const std::vector<Recorded>& r) : r_(r) {}
  void at(std::size_t k) { k_ = k; }
  drivers::DriverStatus read_joints_rt(drivers::JointSample& s) noexcept override {
    s = r_[k_].sample;
    return drivers::DriverStatus::kOk;
  }
  drivers::DriverStatus send_setpoint_rt(const drivers::JointSetpoint&) noexcept override {
    return drivers::DriverStatus::kOk;
  }
  drivers::DriverStatus try_take_frame_rt(drivers::FrameInfo& info) noexcept override {
    if (!r_[k_].frame) {
      return drivers::DriverStatus::kNoData;
    }
    info = r_[k_].info;
    current_ = k_;
    return drivers::DriverStatus::kOk;
  }
  std::span<const std::uint8_t> row_rt(int row) noexcept override {
    const Recorded& r = r_[current_];
    if (row < 0 || row >= r.info.height) {
      return {};
    }
    return {
        r.pixels.data() + static_cast<std::size_t>(row) * static_cast<std::size_t>(r.info.width),
        static_cast<std::size_t>(r.info.width)};
  }

 private:
  const std::vector<Recorded>& r_;
  std::size_t k_ = 0;
  std::size_t current_ = 0;
};

/// Records the inputs of one pass of the closed loop on the simulated cell.
class Recorder final : public drivers::RobotInterface, public drivers::Camera {
 public:
  Recorder(drivers::sim::SimCell& cell, std::vector<Recorded>& out) : cell_(cell), out_(out) {}
  drivers::DriverStatus read_joints_rt(drivers::JointSample& s) noexcept override {
    const auto st = cell_.robot().read_joints_rt(s);
    out_.emplace_back();
    out_.back().sample = s;
    return st;
  }
  drivers::DriverStatus send_setpoint_rt(const drivers::JointSetpoint& sp) noexcept override {
    return cell_.robot().send_setpoint_rt(sp);
  }
  drivers::DriverStatus try_take_frame_rt(drivers::FrameInfo& info) noexcept override {
    const auto st = cell_.camera().try_take_frame_rt(info);
    if (st == drivers::DriverStatus::kOk) {
      Recorded& r = out_.back();
      r.frame = true;
      r.info = info;
      r.pixels.resize(static_cast<std::size_t>(info.width) * static_cast<std::size_t>(info.height));
      for (int y = 0; y < info.height; ++y) {  // the whole frame, as a camera delivers it
        const auto px = cell_.camera().row_rt(y);
        std::copy(px.begin(), px.end(),
                  r.pixels.begin() + static_cast<std::ptrdiff_t>(y) * info.width);
      }
    }
    return st;
  }
  std::span<const std::uint8_t> row_rt(int row) noexcept override {
    return cell_.camera().row_rt(row);
  }

 private:
  drivers::sim::SimCell& cell_;
  std::vector<Recorded>& out_;
};

struct StageRow {
  std::string label;
  std::array<std::vector<double>, rt::kStageCount> us;
};

constexpr std::array<const char*, rt::kStageCount> kStageNames = {
    "joints, history",    "camera module", "upper level",  "vision",
    "inverse kinematics", "feedforward",   "limiter, send"};

double pct(std::vector<double>& v, double p) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0
                   : v[std::min(v.size() - 1,
                                static_cast<std::size_t>(p * static_cast<double>(v.size())))];
}

void bench(const std::string& label, const std::string& config,
           const std::vector<std::string>& sets, int repeats, std::vector<StageRow>& stages) {
  firmware::AppConfig c = firmware::load_app_config(config, sets);
  rt::CycleSetup setup = c.cycle;
  setup.feedforward = firmware::load_feedforward(c);
  const control::JointVector q0 = firmware::start_joints(c);
  std::vector<Recorded> rec;
  {
    drivers::sim::SimCell cell(c.sim, q0);
    Recorder recorder(cell, rec);
    rt::Cycle cycle(setup, rt::CycleDrivers{recorder, recorder});
    drivers::JointSample s;
    cell.robot().read_joints_rt(s);
    control::JointVector q;
    for (int j = 0; j < 6; ++j) {
      q[j] = s.position[static_cast<std::size_t>(j)];
    }
    cycle.start_rt(q);
    const auto n = static_cast<std::int64_t>(
        (cycle.reference().duration() + std::chrono::milliseconds(300)) / setup.period);
    for (std::int64_t k = 0; k < n; ++k) {
      (void)cycle.step_rt(k, {});
      cell.advance_rt();
    }
  }
  Playback play(rec);
  rt::Cycle cycle(setup, rt::CycleDrivers{play, play});
  // Each pass starts the cycle from rest at the recording's first joint sample.
  auto restart = [&] {
    play.at(0);
    control::JointVector q;
    for (int j = 0; j < 6; ++j) {
      q[j] = rec[0].sample.position[static_cast<std::size_t>(j)];
    }
    cycle.start_rt(q);
  };
  std::vector<double> us;
  us.reserve(rec.size() * static_cast<std::size_t>(repeats));
  for (int r = 0; r < repeats; ++r) {
    restart();
    for (std::size_t k = 0; k < rec.size(); ++k) {
      play.at(k);
      const auto t0 = std::chrono::steady_clock::now();
      (void)cycle.step_rt(static_cast<std::int64_t>(k), {});
      const auto t1 = std::chrono::steady_clock::now();
      us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    }
  }
  std::printf("| %s | %d x %d | %zu | %zu | %.1f | %.1f | %.1f | %.1f | %.2f %% |\n", label.c_str(),
              c.cycle.intrinsics.width_px, c.cycle.intrinsics.height_px,
              c.cycle.upper.lookahead_steps + 1, us.size(), pct(us, 0.5), pct(us, 0.99),
              pct(us, 0.999), us.back(), 100.0 * pct(us, 0.999) / 4000.0);
  // The same passes again with the stages timed (a clock read at every stage boundary, so the
  // stages add up to a little more than the whole above).
  StageRow row;
  row.label = label;
  rt::StageTimes times;
  cycle.time_stages(&times);
  for (int r = 0; r < repeats; ++r) {
    restart();
    for (std::size_t k = 0; k < rec.size(); ++k) {
      play.at(k);
      (void)cycle.step_rt(static_cast<std::int64_t>(k), {});
      for (std::size_t i = 0; i < rt::kStageCount; ++i) {
        row.us[i].push_back(static_cast<double>(times.ns[i]) * 1e-3);
      }
    }
  }
  stages.push_back(std::move(row));
}

}  // namespace

int main(int argc, char** argv) {
  const std::string src = argc > 1 ? argv[1] : ".";
  const int repeats = argc > 2 ? std::stoi(argv[2]) : 20;
  std::printf(
      "| config | image | rows/frame (steps) | cycles timed | median us | p99 us | p99.9 us | max "
      "us | p99.9 / 4 ms |\n|---|---|---|---|---|---|---|---|---|\n");
  std::vector<StageRow> stages;
  bench("sim-paper", src + "/config/sim-paper.yaml", {}, repeats, stages);
  bench(
      "sim-paper at 1280x1024", src + "/config/sim-paper.yaml",
      {"camera.width_px=1280", "camera.height_px=1024", "camera.principal_point_px=[639.5, 511.5]"},
      repeats, stages);
  bench("sim-fast", src + "/config/sim-fast.yaml", {}, repeats / 4 + 1, stages);
  std::printf("\nPer stage (us, median / p99 / p99.9), the same passes with each stage timed:\n\n");
  std::printf("| stage |");
  for (const StageRow& r : stages) {
    std::printf(" %s |", r.label.c_str());
  }
  std::printf("\n|---|");
  for (std::size_t i = 0; i < stages.size(); ++i) {
    std::printf("---|");
  }
  std::printf("\n");
  for (std::size_t st = 0; st < rt::kStageCount; ++st) {
    std::printf("| %s |", kStageNames[st]);
    for (StageRow& r : stages) {
      std::printf(" %.1f / %.1f / %.1f |", pct(r.us[st], 0.5), pct(r.us[st], 0.99),
                  pct(r.us[st], 0.999));
    }
    std::printf("\n");
  }
  return 0;
}
