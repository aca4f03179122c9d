// The closed loop in simulation against the must-show figures of the foundation issue.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include "faulting_robot.hpp"
#include "linetrack/firmware/sim_job.hpp"
#include "linetrack/firmware/sim_session.hpp"

namespace linetrack::firmware {
namespace {

AppConfig paper(const std::vector<std::string>& sets = {}) {
  return load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", sets);
}

/// The shipped cell's surface made plain (no texture, glints, cover or crossing): for tests of
/// one effect at a time. The shipped surface is the cell's, tested as shipped where said.
const std::vector<std::string> kPlainSurface = {
    "sim.camera.background_texture=0", "sim.line.texture=0", "sim.line.width_variation=0",
    "sim.line.glints_per_m=0",         "sim.line.gaps_m=[]", "sim.line.crossings=[]"};

std::vector<std::string> plain_surface(const std::vector<std::string>& sets = {}) {
  std::vector<std::string> all = kPlainSurface;
  all.insert(all.end(), sets.begin(), sets.end());
  return all;
}

/// The 250 Hz cell on a plain surface, @p sets after it.
AppConfig fast_plain(const std::vector<std::string>& sets) {
  return load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-fast.yaml",
                         plain_surface(sets));
}

/// The linear arm (six second-order lags and their identified model) instead of the shipped
/// MuJoCo arm: for tests of one effect whose peer figures need the linear arm's low floor (on
/// the MuJoCo arm the cell's own residual, 0.09 mm on sim-paper, hides a 0.02 mm effect).
const std::vector<std::string> kLinearArmPaper = {
    "sim.robot.model=linear", "control.feedforward_file=feedforward/sim-paper.yaml"};
const std::vector<std::string> kLinearArmFast = {
    "sim.robot.model=linear", "control.feedforward_file=feedforward/sim-fast.yaml",
    "identify.future_taps=16", "identify.cross_taps=0"};

/// @p a, then @p b.
std::vector<std::string> operator+(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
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
  // The rows refused are those the shipped surface explains (the cover, glints, the crossing
  // cables), none outside the image or at a window's border; on a plain surface none.
  auto rows = [](const RunSummary& r, vision::RowStatus k) {
    return r.row_status[static_cast<std::size_t>(k)];
  };
  EXPECT_GT(rows(s, vision::RowStatus::kNoContrast), 0U);
  EXPECT_GT(rows(s, vision::RowStatus::kGlint), 0U);
  EXPECT_GT(rows(s, vision::RowStatus::kSecondLine), 0U);
  EXPECT_EQ(rows(s, vision::RowStatus::kOutsideImage), 0U);
  EXPECT_EQ(rows(s, vision::RowStatus::kAtWindowBorder), 0U);
  EXPECT_EQ(run_sim(paper(kPlainSurface), {}).rows_failed, 0U);
  EXPECT_EQ(s.sim.position_limit_violations + s.sim.velocity_limit_violations +
                s.sim.acceleration_limit_violations,
            0U);
  EXPECT_EQ(s.sim.missing_setpoints, 0U);
}

TEST(SimRun, ATriggeredCameraExposesAtThePulsesAndTheStrobeTellsTheLoopWhen) {
  // The cell's camera exposed by the simulated trigger's pulses: a frame per pulse.
  // On the linear arm: its floor shows a frame's wrong stamp (0.09 mm on the MuJoCo arm).
  const RunSummary plain =
      run_sim(paper(kLinearArmPaper + std::vector<std::string>{"camera.triggered=true"}), {});
  ASSERT_TRUE(plain.trigger.has_value());
  EXPECT_EQ(plain.end, RunEnd::kCompleted);
  EXPECT_GT(plain.trigger->pulses, 140U);  // the run is some 155 cycles (2.3 s path, 0.5 s after)
  EXPECT_EQ(plain.trigger->associated, plain.trigger->pulses);
  EXPECT_GE(plain.sim.frames_triggered + 2, plain.trigger->pulses);  // the last one or two due
  EXPECT_LT(plain.mean_path_error_mm, 0.05);
  // Each frame used for the tick of its pulse: the pulse planned for that tick's joint sample.
  EXPECT_EQ(plain.trigger_frames_misassociated, 0U);
  // The check of the check: frames labelled one slot off are reported. (The lateral path error
  // hardly sees it: the points are placed from the pose at the frame's exposure stamp, and one
  // step along the path moves the plan along the line, printed below.)
  const RunSummary shifted =
      run_sim(paper(kLinearArmPaper +
                    std::vector<std::string>{"camera.triggered=true",
                                             "camera.fault_injection.pulse_slot_shift=1"}),
              {});
  EXPECT_GE(shifted.trigger_frames_misassociated * 10, shifted.frames * 9);
  std::cout << "labelled one slot off: " << shifted.trigger_frames_misassociated << " of "
            << shifted.frames << " frames reported, mean path error " << shifted.mean_path_error_mm
            << " mm\n";
  // A camera that exposes 8 ms after its pulse: with the strobe edge reporting it the loop
  // knows when the frame was exposed and follows as closely as before...
  const std::vector<std::string> late = {"camera.triggered=true",
                                         "trigger.sim.strobe_delay_s=0.008",
                                         "trigger.sim.strobe_jitter_s=0.0005"};
  const RunSummary strobe = run_sim(paper(kLinearArmPaper + late), {});
  EXPECT_LT(strobe.mean_path_error_mm, 0.05);
  // ...the peer: the same 8 ms unknown to the loop (the cell's own camera with that true time
  // offset, Table 1's uncompensated dk) is ten times worse.
  const RunSummary unknown = run_sim(
      paper(kLinearArmPaper + std::vector<std::string>{"sim.truth.time_offset_s=0.008"}), {});
  EXPECT_GT(unknown.mean_path_error_mm, 10.0 * strobe.mean_path_error_mm);
  std::cout << "mean path error: triggered " << plain.mean_path_error_mm << " mm, strobe 8 ms "
            << strobe.mean_path_error_mm << " mm, the same delay unknown "
            << unknown.mean_path_error_mm << " mm\n";
}

// The identified feedforward against plain setpoints. On the linear arm (second-order lags
// cutting the bends) at least 5x; on the shipped MuJoCo arm, whose vendor servo feeds its own
// velocity forward (close to a pure delay, which moves the tool along the path, not off it),
// less: measured 0.088 mm with, 0.119 mm without (1.35x), asserted at 1.2x.
TEST(SimRun, TheLowerLevelMatters) {
  const RunSummary with = run_sim(paper(kLinearArmPaper), {});
  const RunSummary without =
      run_sim(paper(kLinearArmPaper + std::vector<std::string>{"control.feedforward=false"}), {});
  EXPECT_FALSE(without.feedforward);
  EXPECT_GE(without.mean_path_error_mm, 5.0 * with.mean_path_error_mm)
      << with.mean_path_error_mm << " mm with, " << without.mean_path_error_mm << " mm without";
  const RunSummary rigid_with = run_sim(paper(), {});
  const RunSummary rigid_without = run_sim(paper({"control.feedforward=false"}), {});
  std::printf("the lower level: linear arm %.4f / %.4f mm, MuJoCo arm %.4f / %.4f mm\n",
              with.mean_path_error_mm, without.mean_path_error_mm, rigid_with.mean_path_error_mm,
              rigid_without.mean_path_error_mm);
  EXPECT_GE(rigid_without.mean_path_error_mm, 1.2 * rigid_with.mean_path_error_mm);
}

TEST(SimRun, TheCalibrationErrorsMatter) {
  const RunSummary perfect = run_sim(paper(), {});
  const RunSummary wrong = run_sim(paper(kPaperErrors), {});
  EXPECT_GE(wrong.mean_path_error_mm, 2.5 * perfect.mean_path_error_mm)
      << perfect.mean_path_error_mm << " mm perfect, " << wrong.mean_path_error_mm
      << " mm with errors";
  EXPECT_GT(wrong.mean_pixel_error_px, perfect.mean_pixel_error_px);
}

// Through a distorting lens the loop reads the rows where its planned points fall and
// undistorts what it measures: it tracks as through the pinhole. The check fails on a lens the
// controller does not know (the same distortion as the calibration's error, nominal none).
TEST(SimRun, ThroughALensTheUndistortedPointsTrackAsThePinhole) {
  const std::string lens = "[-0.25,0.1,0.001,-0.0008]";
  // On the linear arm: its floor (0.02 mm) shows what the lens adds.
  auto cell = [](const std::vector<std::string>& sets) {
    return paper(plain_surface(kLinearArmPaper + sets));
  };
  const RunSummary pinhole = run_sim(cell({"camera.distortion=[0,0,0,0]"}), {});
  const RunSummary known = run_sim(cell({"camera.distortion=" + lens}), {});
  const RunSummary unknown =
      run_sim(cell({"camera.distortion=[0,0,0,0]", "sim.camera.distortion_error=" + lens}), {});
  std::printf("mean path error: pinhole %.4f mm, lens known %.4f mm, lens unknown %.4f mm\n",
              pinhole.mean_path_error_mm, known.mean_path_error_mm, unknown.mean_path_error_mm);
  EXPECT_EQ(known.rows_failed, 0U);
  EXPECT_LE(known.mean_path_error_mm, 1.5 * pinhole.mean_path_error_mm);
  EXPECT_GE(unknown.mean_path_error_mm, 3.0 * pinhole.mean_path_error_mm);
}

std::uint64_t limit_violations(const RunSummary& s) {
  return s.sim.position_limit_violations + s.sim.velocity_limit_violations +
         s.sim.acceleration_limit_violations;
}

/// Runs of one fault at several places along the line: the worst max path error and where, the
/// mean of the runs' means.
struct PlaceSweep {
  double worst = 0.0;
  double worst_at = 0.0;
  double sum = 0.0;
  int runs = 0;
  void add(const RunSummary& s, double at) {
    if (s.max_path_error_mm > worst) {
      worst = s.max_path_error_mm;
      worst_at = at;
    }
    sum += s.mean_path_error_mm;
    ++runs;
  }
  [[nodiscard]] double mean() const { return sum / runs; }
};

// A covered stretch of the cable (4 cm, at full speed 57 ms): the rows over it find no line and
// are counted failed, the upper level bridges it as it bridges missing frames, and the run
// tracks on. A cover longer than the look-ahead can bridge stops the run under control.
TEST(SimRun, ACoveredStretchIsBridgedAndALongerOneStopsUnderControl) {
  // Even light: a row over the cover sees no contrast at all (under the shipped vignetting the
  // whole-row retry finds the dark image border instead: at_window_border, rejected as well).
  const std::vector<std::string> even = {"sim.camera.vignetting=0",
                                         "sim.camera.illumination_gradient=0"};
  auto with = [&](const std::string& gaps) {
    std::vector<std::string> sets = plain_surface(even);
    sets.push_back("sim.line.gaps_m=" + gaps);
    return paper(sets);
  };
  const RunSummary plain = run_sim(with("[]"), {});
  const RunSummary gap = run_sim(with("[0.40,0.44]"), {});
  const RunSummary cover = run_sim(with("[0.40,0.60]"), {});
  std::printf(
      "covered 4 cm at 0.40 m: %llu rows failed (%llu no contrast), mean path error %.4f mm "
      "(%.4f without); 20 cm: %s at step %lld\n",
      static_cast<unsigned long long>(gap.rows_failed),
      static_cast<unsigned long long>(
          gap.row_status[static_cast<std::size_t>(vision::RowStatus::kNoContrast)]),
      gap.mean_path_error_mm, plain.mean_path_error_mm, cover.vision_lost ? "lost" : "kept",
      static_cast<long long>(cover.vision_lost_step));
  EXPECT_EQ(plain.rows_failed, 0U);
  EXPECT_GT(gap.row_status[static_cast<std::size_t>(vision::RowStatus::kNoContrast)], 10U);
  // The 4 cm cover at 20 places along the line (its bends and inflections): each bridged. Held
  // flat instead: 5.5 mm at 0.40 m; continued along the newest two's slope until the far side
  // is seen: up to 15 mm (at 0.75 m), 0.26 mm mean over the places.
  PlaceSweep sweep;
  for (int at = 25; at <= 120; at += 5) {
    std::string gaps = "[";
    gaps += std::to_string(0.01 * at) + "," + std::to_string(0.01 * at + 0.04) + "]";
    const RunSummary s = run_sim(with(gaps), {});
    EXPECT_FALSE(s.vision_lost) << gaps;
    EXPECT_EQ(std::string(to_string(s.end)), "completed") << gaps;
    EXPECT_EQ(limit_violations(s), 0U) << gaps;
    sweep.add(s, 0.01 * at);
  }
  std::printf(
      "4 cm covered at %d places: worst max path error %.3f mm (at %.2f m), mean of the "
      "means %.4f mm\n",
      sweep.runs, sweep.worst, sweep.worst_at, sweep.mean());
  EXPECT_LE(sweep.worst, 1.5);
  EXPECT_LE(sweep.mean(), 2.5 * plain.mean_path_error_mm);
  EXPECT_TRUE(cover.vision_lost);
  EXPECT_EQ(limit_violations(cover), 0U);
}

// A row that misses the cable in its window is searched again over a wider window, not the
// whole row: over a cover at 1.05 m the whole row held only the -35 degree crossing cable from
// 0.9 m, 150 mm aside, and its point was taken as the line (15.9 mm max path error, 15 limited
// setpoints, rows outside the image after it).
TEST(SimRun, ARowOverACoverNeverTakesACableFarAsideForTheLine) {
  const RunSummary s = run_sim(
      paper(plain_surface({"sim.line.crossings=[0.9,-35]", "sim.line.gaps_m=[1.05,1.09]"})), {});
  std::printf(
      "a cover 15 cm past a crossing: %.4f mm mean, %.4f mm max path error, %llu rows "
      "no_contrast\n",
      s.mean_path_error_mm, s.max_path_error_mm,
      static_cast<unsigned long long>(
          s.row_status[static_cast<std::size_t>(vision::RowStatus::kNoContrast)]));
  EXPECT_LE(s.max_path_error_mm, 0.5);
  EXPECT_EQ(s.row_status[static_cast<std::size_t>(vision::RowStatus::kOutsideImage)], 0U);
  EXPECT_GT(s.row_status[static_cast<std::size_t>(vision::RowStatus::kNoContrast)], 10U);
  EXPECT_EQ(s.setpoints_limited, 0U);
}

// The 250 Hz cell smooths each frame's points by a cubic (control.smoothing_degree 3): the rows
// a cover refuses between measured ones take the frame's cubic. Bridged between what other
// frames saw on either side instead, the path kinked where the far side came into view and the
// feedforward amplified the kink beyond the limits: up to 5.9 mm (at 0.90 m), 0.078 mm mean.
TEST(SimRun, OnTheFastCellEachFramesCubicSpansACover) {
  auto fast = [](const std::string& gaps) { return fast_plain({"sim.line.gaps_m=" + gaps}); };
  const RunSummary plain = run_sim(fast("[]"), {});
  PlaceSweep sweep;
  for (int at = 25; at <= 120; at += 5) {
    std::string gaps = "[";
    gaps += std::to_string(0.01 * at) + "," + std::to_string(0.01 * at + 0.04) + "]";
    const RunSummary s = run_sim(fast(gaps), {});
    EXPECT_FALSE(s.vision_lost) << gaps;
    EXPECT_EQ(limit_violations(s), 0U) << gaps;
    sweep.add(s, 0.01 * at);
  }
  std::printf(
      "sim-fast, 4 cm covered at %d places: worst max path error %.3f mm (at %.2f m), mean of "
      "the means %.4f mm (%.4f uncovered)\n",
      sweep.runs, sweep.worst, sweep.worst_at, sweep.mean(), plain.mean_path_error_mm);
  EXPECT_LE(sweep.worst, 0.5);
  EXPECT_LE(sweep.mean(), 1.5 * plain.mean_path_error_mm);
}

// Through the lens a cover's edge cuts the cable's run in a row obliquely: a narrower run whose
// centre is off the cable's. The frame's width gate rejects it (bad_width); without the gate
// those few points bend the path (sim-fast, 25 rows a frame, each step seen 25 times).
// Judged on the points as measured (control.smoothing_degree -1): sim-fast's shipped cubic
// through each frame's 25 points evens a few cut rows out as well (0.0243 mm without the gate).
TEST(SimRun, TheWidthGateKeepsACoversCutRunsOutOfThePath) {
  // On the linear arm: its floor shows the cut runs' 0.1 mm (on the MuJoCo arm 0.157 mm
  // uncovered, 0.158 gated, 0.223 ungated).
  auto fast = [](std::vector<std::string> sets) {
    sets.emplace_back("control.smoothing_degree=-1");
    return fast_plain(kLinearArmFast + sets);
  };
  const RunSummary plain = run_sim(fast({"sim.line.gaps_m=[]"}), {});
  const RunSummary gated = run_sim(fast({"sim.line.gaps_m=[0.52,0.555]"}), {});
  const RunSummary ungated =
      run_sim(fast({"sim.line.gaps_m=[0.52,0.555]", "vision.max_width_deviation=0"}), {});
  std::printf(
      "sim-fast, a 35 mm cover: %.4f mm mean path error with the width gate (%llu rows "
      "bad_width), %.4f mm without it, %.4f mm uncovered\n",
      gated.mean_path_error_mm,
      static_cast<unsigned long long>(
          gated.row_status[static_cast<std::size_t>(vision::RowStatus::kBadWidth)]),
      ungated.mean_path_error_mm, plain.mean_path_error_mm);
  EXPECT_GT(gated.row_status[static_cast<std::size_t>(vision::RowStatus::kBadWidth)], 0U);
  EXPECT_LE(gated.mean_path_error_mm, 1.5 * plain.mean_path_error_mm);
  EXPECT_GE(ungated.mean_path_error_mm, 5.0 * plain.mean_path_error_mm);
}

// A rolling shutter (camera.line_time_s: rows exposed 20 us apart, 11.5 ms from the first row
// to the last): the loop plans each look-ahead row from the pose of its own instant and places
// its point from that pose (docs/cameras.md). Known to the loop it tracks as with a global
// shutter; the check of the check: the same camera with the loop unaware (the line time as the
// camera's error) is far worse. On the linear arm and a plain surface (a floor of 0.02 mm).
TEST(SimRun, ARollingShutterKnownToTheLoopTracksAsAGlobalOne) {
  auto cell = [](const std::vector<std::string>& sets) {
    return paper(plain_surface(kLinearArmPaper + sets));
  };
  const RunSummary global = run_sim(cell({}), {});
  const RunSummary known = run_sim(cell({"camera.line_time_s=2e-5"}), {});
  const RunSummary unknown = run_sim(cell({"sim.camera.line_time_error_s=2e-5"}), {});
  std::printf(
      "rolling shutter 20 us a row: known %.4f mm, unknown %.4f mm, a global shutter %.4f mm\n",
      known.mean_path_error_mm, unknown.mean_path_error_mm, global.mean_path_error_mm);
  EXPECT_EQ(known.end, RunEnd::kCompleted);
  EXPECT_LE(known.mean_path_error_mm, 1.2 * global.mean_path_error_mm);
  EXPECT_GE(unknown.mean_path_error_mm, 5.0 * global.mean_path_error_mm);
  EXPECT_EQ(limit_violations(known), 0U);
}

// The cell's surface as a real one looks: a textured plane, a textured cable of varying width
// with glints, two cables across it. The rows that see a glint or the other cable are refused
// (glint, second_line, bad_width), the upper level bridges them, and the run tracks on.
TEST(SimRun, GlintsAndCrossingCablesAreRefusedAndBridged) {
  // Against the plain surface, the shipped surface's effects without its cover.
  const RunSummary plain = run_sim(paper(kPlainSurface), {});
  const RunSummary real =
      run_sim(paper(plain_surface({"sim.camera.background_texture=0.05", "sim.line.texture=0.1",
                                   "sim.line.width_variation=0.1", "sim.line.glints_per_m=20",
                                   "sim.line.crossings=[0.5,60,0.9,-35]"})),
              {});
  auto count = [](const RunSummary& s, vision::RowStatus k) {
    return static_cast<unsigned long long>(s.row_status[static_cast<std::size_t>(k)]);
  };
  std::printf(
      "a real surface: %llu rows refused for a glint, %llu for a second run, %llu for their "
      "width; mean path error %.4f mm (max %.4f), plain %.4f mm (max %.4f)\n",
      count(real, vision::RowStatus::kGlint), count(real, vision::RowStatus::kSecondLine),
      count(real, vision::RowStatus::kBadWidth), real.mean_path_error_mm, real.max_path_error_mm,
      plain.mean_path_error_mm, plain.max_path_error_mm);
  EXPECT_EQ(std::string(to_string(real.end)), "completed");
  EXPECT_GT(count(real, vision::RowStatus::kGlint), 10U);
  EXPECT_GT(count(real, vision::RowStatus::kSecondLine), 10U);
  EXPECT_LE(real.mean_path_error_mm, 1.5 * plain.mean_path_error_mm);
  EXPECT_LE(real.max_path_error_mm, 0.5);
  EXPECT_EQ(real.sim.position_limit_violations + real.sim.velocity_limit_violations +
                real.sim.acceleration_limit_violations,
            0U);
}

// A textured plane makes the measured line rough at the scale of a few mm (the plane's pattern
// is fixed, so frames agree on it and their mean keeps it); the feedforward amplifies that into
// accelerations beyond the limits on the 4 ms cell. The frame's cubic (control.smoothing_degree)
// keeps the plan smooth. Where the path ends the look-ahead rows all see its end point: a fit
// through points that do not spread along the line is not made (it was singular there and,
// with a rotation error making the points differ a little, its polynomial anything: 157
// limited setpoints, the desired joints jumping by 100x the acceleration limit).
TEST(SimRun, OnATexturedPlaneTheSmoothedPlanKeepsTheLimiterIdle) {
  // On the linear arm, whose identified model amplifies the measurement's roughness most (on
  // the MuJoCo arm's model: 11 limited as measured, 0 smoothed, 0.158 mm either way).
  auto fast = [](std::vector<std::string> sets) {
    sets.emplace_back("sim.camera.background_texture=0.05");
    return fast_plain(kLinearArmFast + sets);
  };
  const RunSummary raw = run_sim(fast({"control.smoothing_degree=-1"}), {});
  const RunSummary smoothed = run_sim(fast({"control.smoothing_degree=3"}), {});
  // Table 1's time+scale row: the paper's errors, the rotation uncorrected (the look-ahead
  // points that see the path's end differ a little).
  std::vector<std::string> errors = kPaperErrors;
  errors.emplace_back("control.smoothing_degree=3");
  RunOptions time_scale;
  time_scale.initial.time_offset_s = 0.01;
  time_scale.initial.scale_error = 0.003;
  const RunSummary rotated = run_sim(fast(errors), time_scale);
  std::printf(
      "sim-fast on a textured plane: %llu limited setpoints as measured (%.4f mm), %llu smoothed "
      "(%.4f mm), %llu smoothed with 15 mrad uncorrected (%.4f mm, %s)\n",
      static_cast<unsigned long long>(raw.setpoints_limited), raw.mean_path_error_mm,
      static_cast<unsigned long long>(smoothed.setpoints_limited), smoothed.mean_path_error_mm,
      static_cast<unsigned long long>(rotated.setpoints_limited), rotated.mean_path_error_mm,
      to_string(rotated.end));
  EXPECT_GT(raw.setpoints_limited, 50U);
  EXPECT_LE(smoothed.setpoints_limited, 5U);
  EXPECT_LE(smoothed.mean_path_error_mm, raw.mean_path_error_mm);
  EXPECT_LE(rotated.setpoints_limited, 5U);
  EXPECT_EQ(rotated.end, RunEnd::kCompleted);
  EXPECT_EQ(limit_violations(smoothed) + limit_violations(rotated), 0U);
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
  // On a plain surface: on the shipped one the camera looks at the 60 degree crossing when
  // these frames are lost (below).
  const RunSummary base = run_sim(paper(kPlainSurface), {});
  // Frames of 1.0 s .. 1.06 s never arrive (the arm at full speed on the line).
  const RunSummary s =
      run_sim(paper(plain_surface({"sim.drop_frames_from_s=1.0", "sim.drop_frames=3"})), {});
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
  EXPECT_EQ(s.end, RunEnd::kVisionLost);
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  std::printf("vision lost: last commanded speed %.3g rad/s after %llu stop cycles\n",
              s.last_command_speed_rad_s, static_cast<unsigned long long>(s.stop_cycles));
  // The executable reports it and exits with 1.
  const std::string cmd = std::string(LINETRACK_BINARY) + " run -c " + LINETRACK_SOURCE_DIR +
                          "/config/sim-paper.yaml --set sim.drop_frames_from_s=1.0 --set "
                          "sim.drop_frames=1000 >/dev/null 2>&1";
  const int status = std::system(cmd.c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << status;
}

// Three frames lost at each of 14 places along the shipped line (its bends, its inflections): the
// continuation past the last frame's look-ahead (a parabola through its newest 28 mm) keeps the
// path within a millimetre. Along the newest two's slope it was up to 13.3 mm where a tight bend
// began during the loss.
TEST(SimRun, ThreeFramesLostAnywhereAlongTheLineCostLessThanAMillimetre) {
  PlaceSweep sweep;
  for (int tenth = 4; tenth <= 17; ++tenth) {
    const std::string from = "sim.drop_frames_from_s=" + std::to_string(0.1 * tenth);
    const RunSummary s = run_sim(paper(plain_surface({from, "sim.drop_frames=3"})), {});
    ASSERT_EQ(s.sim.frames_dropped, 3U) << from;
    ASSERT_FALSE(s.vision_lost) << from;
    EXPECT_EQ(limit_violations(s), 0U) << from;
    sweep.add(s, 0.1 * tenth);
  }
  std::printf(
      "3 frames lost at %d places: worst max path error %.3f mm (lost from %.1f s), mean of "
      "the means %.4f mm\n",
      sweep.runs, sweep.worst, sweep.worst_at, sweep.mean());
  EXPECT_LT(sweep.worst, 1.0);
}

TEST(RunEnd, TheWholePathIsCompletedAndEndsAtRest) {
  const RunSummary s = run_sim(paper(), {});
  std::printf("completed: last commanded speed %.3g rad/s, %llu stop cycles\n",
              s.last_command_speed_rad_s, static_cast<unsigned long long>(s.stop_cycles));
  EXPECT_EQ(s.end, RunEnd::kCompleted);
  EXPECT_STREQ(to_string(s.end), "completed");
  EXPECT_FALSE(s.fault);
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  EXPECT_EQ(limit_violations(s), 0U);
}

TEST(RunEnd, ADurationThatEndsMidPathIsAControlledStop) {
  // 1.2 s: the arm at full speed on the line (about 0.7 rad/s on the fastest joint). Ending the
  // loop there left the robot with a moving setpoint; now the limiter brakes it to rest.
  RunOptions o;
  o.duration_s = 1.2;
  const RunSummary s = run_sim(paper(), o);
  std::printf("duration 1.2 s: last commanded speed %.3g rad/s after %llu stop cycles\n",
              s.last_command_speed_rad_s, static_cast<unsigned long long>(s.stop_cycles));
  EXPECT_EQ(s.end, RunEnd::kDuration);
  EXPECT_STREQ(to_string(s.end), "duration");
  EXPECT_FALSE(s.fault);
  EXPECT_EQ(s.end_tick, 59);
  EXPECT_GT(s.stop_cycles, 5U);  // braking took time: it was moving
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  EXPECT_EQ(limit_violations(s), 0U);
  EXPECT_EQ(s.sim.missing_setpoints, 0U);
}

TEST(RunEnd, ARobotFaultBrakesTheCommandWhileTheDrivesQuickStop) {
  // The interface faults at setpoint 60 (1.2 s, full speed). Its drives stop on their own
  // (quick stop); the loop holds and brakes its command as well, waits out the drives' ramp,
  // and reports the fault. Nothing it sends breaks a limit, before the fault or after.
  const AppConfig c = paper();
  test::FaultingRobot robot(start_joints(c), c.cycle.limits, c.cycle.period, 60, false);
  SimSession session(c, control::CalibrationParams{}, false, true, &robot);
  const RunSummary s = session.run_pass({});
  std::printf(
      "robot fault: %.3g rad/s at the fault, last commanded %.3g rad/s (%lld setpoints "
      "after it), velocity %.2f, acceleration %.2f of the limits\n",
      robot.speed_at_fault, s.last_command_speed_rad_s,
      static_cast<long long>(robot.setpoints_after_fault), robot.max_velocity_ratio,
      robot.max_acceleration_ratio);
  EXPECT_EQ(s.end, RunEnd::kRobotFault);
  EXPECT_STREQ(to_string(s.end), "robot_fault");
  EXPECT_TRUE(s.fault);
  EXPECT_EQ(s.end_tick, 60);
  EXPECT_GT(robot.speed_at_fault, 0.1);  // it was moving
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  EXPECT_LT(robot.last_speed_after_fault, 1e-3);
  EXPECT_TRUE(s.end_at_rest);
  // The loop ran on for the drives' ramp (1 s) before it ended.
  EXPECT_GE(robot.setpoints_after_fault, 50);
  EXPECT_LE(robot.max_velocity_ratio, 1.0);
  EXPECT_LE(robot.max_acceleration_ratio, 1.0);
}

TEST(RunEnd, ACameraDriverFaultIsAControlledStop) {
  // From 1.2 s on every take of the simulated camera fails with a fatal driver error.
  const AppConfig c = paper({"sim.camera_fault_from_s=1.2"});
  const RunSummary s = run_sim(c, {});
  std::printf("camera driver fault: last commanded speed %.3g rad/s after %llu stop cycles\n",
              s.last_command_speed_rad_s, static_cast<unsigned long long>(s.stop_cycles));
  EXPECT_EQ(s.end, RunEnd::kDriverFault);
  EXPECT_STREQ(to_string(s.end), "driver_fault");
  EXPECT_TRUE(s.fault);
  EXPECT_FALSE(s.vision_lost);  // stopped at the fault, not after the look-ahead ran out
  EXPECT_EQ(s.end_tick, 60);
  EXPECT_GT(s.stop_cycles, 5U);
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  EXPECT_EQ(limit_violations(s), 0U);
  // The executable reports it by name and exits with 1.
  const std::string out = (std::filesystem::temp_directory_path() /
                           ("linetrack-end-" + std::to_string(::getpid()) + ".json"))
                              .string();
  const std::string cmd = std::string(LINETRACK_BINARY) + " run -c " + LINETRACK_SOURCE_DIR +
                          "/config/sim-paper.yaml --json --set sim.camera_fault_from_s=1.2 >" +
                          out + " 2>/dev/null";
  const int status = std::system(cmd.c_str());
  std::stringstream json;
  json << std::ifstream(out).rdbuf();
  std::filesystem::remove(out);
  EXPECT_NE(json.str().find(R"("reason":"driver_fault")"), std::string::npos) << json.str();
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << status;
}

}  // namespace
}  // namespace linetrack::firmware
