// The closed loop in simulation against the must-show figures of the foundation issue.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "linetrack/firmware/sim_job.hpp"

namespace linetrack::firmware {
namespace {

AppConfig paper(const std::vector<std::string>& sets = {}) {
  return load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", sets);
}

const std::vector<std::string> kPaperErrors = {"sim.truth.time_offset_s=0.01",
                                               "sim.truth.optical_axis_rotation_rad=0.015",
                                               "sim.truth.scale_error=0.003"};

TEST(SimRun, PerfectCalibrationFollowsTheLineClosely) {
  const RunSummary s = run_sim(paper(), {});
  RecordProperty("mean_path_error_mm", std::to_string(s.mean_path_error_mm));
  EXPECT_GT(s.cycles_evaluated, 50U);
  EXPECT_LE(s.mean_path_error_mm, 0.15);
  EXPECT_GT(s.mean_path_error_mm, 0.0);
  EXPECT_EQ(s.rows_failed, 0U);
  EXPECT_EQ(s.sim.position_limit_violations + s.sim.velocity_limit_violations +
                s.sim.acceleration_limit_violations,
            0U);
  EXPECT_EQ(s.sim.missing_setpoints, 0U);
}

TEST(SimRun, TheLowerLevelMatters) {
  const RunSummary with = run_sim(paper(), {});
  const RunSummary without = run_sim(paper({"control.feedforward=false"}), {});
  EXPECT_FALSE(without.feedforward);
  EXPECT_GE(without.mean_path_error_mm, 5.0 * with.mean_path_error_mm)
      << with.mean_path_error_mm << " mm with, " << without.mean_path_error_mm << " mm without";
}

TEST(SimRun, TheCalibrationErrorsMatter) {
  const RunSummary perfect = run_sim(paper(), {});
  const RunSummary wrong = run_sim(paper(kPaperErrors), {});
  EXPECT_GE(wrong.mean_path_error_mm, 2.5 * perfect.mean_path_error_mm)
      << perfect.mean_path_error_mm << " mm perfect, " << wrong.mean_path_error_mm
      << " mm with errors";
  EXPECT_GT(wrong.mean_pixel_error_px, perfect.mean_pixel_error_px);
}

TEST(SimRun, DeterministicForASeed) {
  const RunSummary a = run_sim(paper(), {});
  const RunSummary b = run_sim(paper(), {});
  const RunSummary c = run_sim(paper({"sim.seed=2"}), {});
  EXPECT_EQ(a.mean_path_error_mm, b.mean_path_error_mm);
  EXPECT_EQ(a.max_pixel_error_px, b.max_pixel_error_px);
  EXPECT_NE(a.mean_path_error_mm, c.mean_path_error_mm);
}

TEST(SimRun, CsvHasOneRowPerCycle) {
  const std::string csv = (std::filesystem::temp_directory_path() /
                           ("linetrack-run-" + std::to_string(::getpid()) + ".csv"))
                              .string();
  RunOptions o;
  o.csv_file = csv;
  o.duration_s = 1.0;
  const RunSummary s = run_sim(paper(), o);
  std::ifstream in(csv);
  std::string line;
  std::size_t lines = 0;
  while (std::getline(in, line)) {
    ++lines;
  }
  // The 50 cycles of the second, then the controlled stop (the arm was at full speed).
  EXPECT_EQ(s.end_tick, 49);
  EXPECT_GT(s.stop_cycles, 5U);
  EXPECT_EQ(s.cycles, 50U + s.stop_cycles);
  EXPECT_EQ(lines, s.cycles + 1);
  std::filesystem::remove(csv);
}

TEST(Identify, ReproducesTheCommittedModelAndBeatsPlainCommands) {
  const AppConfig c = paper();
  const IdentifyResult r = identify(c);
  EXPECT_LT(r.rms_error_feedforward_rad * 20.0, r.rms_error_plain_rad);
  const control::FeedforwardModel committed = load_feedforward(c);
  ASSERT_EQ(committed.future_taps, r.model.future_taps);
  ASSERT_EQ(committed.past_taps, r.model.past_taps);
  for (std::size_t j = 0; j < 6; ++j) {
    for (std::size_t i = 0; i < r.model.future_taps; ++i) {
      EXPECT_NEAR(committed.future[j][i], r.model.future[j][i], 1e-6)
          << "config/feedforward/sim-paper.yaml is stale: run `linetrack identify -c "
             "config/sim-paper.yaml`";
    }
  }
}

TEST(SimRun, AFewLostFramesAreBridgedByTheLastLookAhead) {
  const RunSummary base = run_sim(paper(), {});
  // Frames of 1.0 s .. 1.06 s never arrive (the arm at full speed on the line).
  const RunSummary s = run_sim(paper({"sim.drop_frames_from_s=1.0", "sim.drop_frames=3"}), {});
  std::printf("3 frames lost: %.4f mm (none lost: %.4f mm)\n", s.mean_path_error_mm,
              base.mean_path_error_mm);
  EXPECT_EQ(s.sim.frames_dropped, 3U);
  EXPECT_FALSE(s.vision_lost);
  EXPECT_EQ(s.cycles, base.cycles);
  // The look-ahead of the last frame before the gap covers it: the error stays of the same order.
  EXPECT_LT(s.mean_path_error_mm, 2.0 * base.mean_path_error_mm + 0.02);
}

TEST(SimRun, LosingTheLineForLongerIsAControlledStopWithinTheLimits) {
  const AppConfig c = paper({"sim.drop_frames_from_s=1.0", "sim.drop_frames=1000"});
  const RunSummary s = run_sim(c, {});
  ASSERT_TRUE(s.vision_lost);
  // The frame of step 49 is the last (it arrives at step 50); step 50 + max_missing + 1 gives up.
  EXPECT_EQ(c.cycle.max_missing_frames, 5U);
  EXPECT_EQ(s.vision_lost_step, 56);
  const RunSummary full = run_sim(paper(), {});
  EXPECT_LT(s.cycles, full.cycles);  // stopped, at rest, before the end of the path
  EXPECT_EQ(s.sim.position_limit_violations + s.sim.velocity_limit_violations +
                s.sim.acceleration_limit_violations,
            0U);
  // The executable reports it and exits with 1.
  const std::string cmd = std::string(LINETRACK_BINARY) + " run -c " + LINETRACK_SOURCE_DIR +
                          "/config/sim-paper.yaml --set sim.drop_frames_from_s=1.0 --set "
                          "sim.drop_frames=1000 >/dev/null 2>&1";
  const int status = std::system(cmd.c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << status;
}

}  // namespace
}  // namespace linetrack::firmware
