// State that outlives a run: the stored calibration (round trip, per-parameter merge, the guard
// rails against another cell or arm, malformed files), the atomic write under SIGKILL, the
// recordings' budget, and `run --adapt` storing what the next run starts from.
#include "linetrack/firmware/calibration_state.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

namespace linetrack::firmware {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

class CalibrationStateTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("lt-state-" + std::to_string(::getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  AppConfig config(const std::string& name = "sim-paper",
                   std::vector<std::string> more = {}) const {
    more.push_back("state.dir=" + dir_.string());
    return load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/" + name + ".yaml", more);
  }
  static std::string read(const fs::path& p) {
    std::stringstream s;
    s << std::ifstream(p).rdbuf();
    return s.str();
  }
  fs::path dir_;
};

StoredParameter param(double v, double se) { return {true, v, se, utc_now(), "test"}; }

TEST_F(CalibrationStateTest, RoundTripKeepsEveryParameterWithItsProvenance) {
  const AppConfig c = config();
  EXPECT_FALSE(read_stored_calibration(c).has_value());
  StoredCalibration s = stored_or_new(c);
  EXPECT_EQ(s.cell, "sim-paper");
  s.optical_axis_rotation_rad = param(0.0150161, 2.1e-5);
  write_stored_calibration(c, s);
  const std::optional<StoredCalibration> back = read_stored_calibration(c);
  ASSERT_TRUE(back.has_value());
  EXPECT_DOUBLE_EQ(back->optical_axis_rotation_rad.value, 0.0150161);
  EXPECT_DOUBLE_EQ(back->optical_axis_rotation_rad.se, 2.1e-5);
  EXPECT_EQ(back->optical_axis_rotation_rad.source, "test");
  EXPECT_FALSE(back->time_offset_s.present);  // never learned: the nominal 0
  EXPECT_DOUBLE_EQ(back->params().time_offset_s, 0.0);
  EXPECT_DOUBLE_EQ(back->params().optical_axis_rotation_rad, 0.0150161);
  // No temporary file is left beside it.
  std::size_t files = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(dir_)) {
    ++files;
  }
  EXPECT_EQ(files, 1U);
  EXPECT_TRUE(reset_stored_calibration(c));
  EXPECT_FALSE(read_stored_calibration(c).has_value());
  EXPECT_FALSE(reset_stored_calibration(c));
}

TEST_F(CalibrationStateTest, ASetFromAnotherArmOrCameraIsRefusedByName) {
  StoredCalibration s = stored_or_new(config());
  s.optical_axis_rotation_rad = param(0.015, 2e-5);
  write_stored_calibration(config(), s);
  // The same cell with another hand-eye transform: its calibration means something else.
  try {
    (void)read_stored_calibration(
        config("sim-paper", {"robot.camera_mount.flange_to_camera_m=[0.0, 0.0, 0.12]"}));
    FAIL() << "a set learned with another mount was accepted";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("sim-paper.calibration.yaml: fingerprint"));
    EXPECT_THAT(e.what(), HasSubstr("another arm or camera"));
    EXPECT_THAT(e.what(), HasSubstr("calibration reset"));
  }
  // The camera's intrinsics are part of it too; what the calibration is not relative to is not.
  EXPECT_THROW((void)read_stored_calibration(
                   config("sim-paper", {"camera.focal_length_px=[1010.0, 1010.0]"})),
               ConfigError);
  EXPECT_TRUE(read_stored_calibration(config("sim-paper", {"vision.min_contrast=30"})));
}

TEST_F(CalibrationStateTest, ASetCopiedFromAnotherCellIsRefusedByName) {
  StoredCalibration s = stored_or_new(config("sim-fast"));
  s.optical_axis_rotation_rad = param(0.01, 1e-5);
  write_stored_calibration(config("sim-fast"), s);
  fs::copy_file(dir_ / "sim-fast.calibration.yaml", dir_ / "sim-paper.calibration.yaml");
  try {
    (void)read_stored_calibration(config());
    FAIL() << "a set of another cell was accepted";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("learned for cell 'sim-fast', not for 'sim-paper'"));
  }
}

TEST_F(CalibrationStateTest, AMalformedFileNamesFileLineAndKey) {
  const AppConfig c = config();
  StoredCalibration s = stored_or_new(c);
  s.optical_axis_rotation_rad = param(0.015, 2e-5);
  write_stored_calibration(c, s);
  const fs::path p = calibration_state_path(c);
  std::string text = read(p);
  text.replace(text.find("  value: "), 9, "  value: x");
  std::ofstream(p) << text;
  try {
    (void)read_stored_calibration(c);
    FAIL() << "a malformed value was accepted";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr(p.string() + ":6"));
    EXPECT_THAT(e.what(), HasSubstr("optical_axis_rotation_rad.value"));
  }
  EXPECT_THROW((void)calibration_state_path(load_app_config(
                   std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {})),
               ConfigError);  // no state.dir: said so, not guessed
}

TEST_F(CalibrationStateTest, AKilledWriterLeavesTheOldFileOrTheNewOneNeverHalfOfOne) {
  const fs::path file = dir_ / "state.yaml";
  // Old and new texts large enough that a write takes many syscalls.
  const std::string old_text(1 << 20, 'a');
  const std::string new_text(1 << 20, 'b');
  write_file_atomically(file, old_text);
  int saw_old = 0;
  int saw_new = 0;
  for (int i = 0; i < 20; ++i) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      while (true) {
        write_file_atomically(file, (i % 2) == 0 ? new_text : old_text);
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5 + 3 * i));
    ::kill(pid, SIGKILL);
    int status = 0;
    ::waitpid(pid, &status, 0);
    const std::string now = read(file);
    ASSERT_TRUE(now == old_text || now == new_text)
        << "half a file after kill " << i << ": " << now.size() << " bytes";
    saw_old += now == old_text ? 1 : 0;
    saw_new += now == new_text ? 1 : 0;
  }
  std::printf("after 20 kills: %d times the old text, %d times the new one\n", saw_old, saw_new);
  // For comparison (not asserted: it depends on when the kill lands), a writer that writes the
  // file in place under the same kills.
  int half = 0;
  for (int i = 0; i < 20; ++i) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      while (true) {
        std::ofstream(file) << ((i % 2) == 0 ? new_text : old_text);
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5 + 3 * i));
    ::kill(pid, SIGKILL);
    int status = 0;
    ::waitpid(pid, &status, 0);
    const std::string now = read(file);
    half += now == old_text || now == new_text ? 0 : 1;
  }
  std::printf("a writer in place: %d of 20 kills left half a file\n", half);
}

TEST_F(CalibrationStateTest, RecordingsStayWithinTheBudgetOldestFirstNeverTheCurrentOne) {
  const AppConfig c = config("sim-paper", {"state.recordings_budget_mb=1"});
  const fs::path rec = dir_ / "recordings";
  fs::create_directories(rec);
  const auto t0 = fs::file_time_type::clock::now();
  for (int i = 0; i < 5; ++i) {
    const fs::path p = rec / ("r" + std::to_string(i) + ".mcap");
    std::ofstream(p) << std::string(400 * 1024, 'x');
    fs::last_write_time(p, t0 - std::chrono::hours(5 - i));  // r0 oldest
  }
  std::ofstream(rec / "notes.txt") << "not a recording";
  // r0 is the one being written (oldest by time, still never removed).
  const std::size_t removed = prune_recordings(c, rec / "r0.mcap");
  EXPECT_EQ(removed, 3U);  // 5 x 400 KiB -> 2 x 400 KiB within 1 MiB
  EXPECT_TRUE(fs::exists(rec / "r0.mcap"));
  EXPECT_FALSE(fs::exists(rec / "r1.mcap"));
  EXPECT_FALSE(fs::exists(rec / "r3.mcap"));
  EXPECT_TRUE(fs::exists(rec / "r4.mcap"));
  EXPECT_TRUE(fs::exists(rec / "notes.txt"));
  const fs::path next = new_recording_path(c);
  EXPECT_EQ(next.parent_path(), rec);
  EXPECT_THAT(next.filename().string(), HasSubstr("sim-paper-"));
}

struct Child {
  int status = 0;
  std::string out;
  std::string err;
};

Child run_linetrack(const std::string& args) {
  const fs::path dir = fs::temp_directory_path();
  const std::string out = (dir / ("lt-cs-out-" + std::to_string(::getpid()))).string();
  const std::string err = (dir / ("lt-cs-err-" + std::to_string(::getpid()))).string();
  Child c;
  c.status =
      std::system((std::string(LINETRACK_BINARY) + " " + args + " >" + out + " 2>" + err).c_str());
  std::stringstream so;
  so << std::ifstream(out).rdbuf();
  std::stringstream se;
  se << std::ifstream(err).rdbuf();
  c.out = so.str();
  c.err = se.str();
  fs::remove(out);
  fs::remove(err);
  return c;
}

TEST_F(CalibrationStateTest, TheNextRunStartsFromWhatRunAdaptLearned) {
  const std::string cfg = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  const std::string state = " --set state.dir=" + dir_.string();
  // The camera is turned by 15 mrad about its optical axis; the nominal calibration says 0.
  const std::string truth = " --set sim.truth.optical_axis_rotation_rad=0.015";
  const Child first = run_linetrack("run -c " + cfg + " --adapt --json" + state + truth);
  ASSERT_EQ(first.status, 0) << first.err;
  EXPECT_THAT(first.err, HasSubstr("state: stored rotation"));
  const Child show = run_linetrack("calibration show --json -c " + cfg + state);
  ASSERT_EQ(show.status, 0) << show.err;
  const auto j = nlohmann::json::parse(show.out);
  ASSERT_TRUE(j["stored"].get<bool>());
  const double rot = j["optical_axis_rotation_rad"]["value"].get<double>();
  const double se = j["optical_axis_rotation_rad"]["se"].get<double>();
  // Evaluation against the truth: within 0.2 mrad (the run's own estimate, not a copy of it).
  EXPECT_NEAR(rot, 0.015, 2e-4);
  EXPECT_GT(se, 0.0);
  EXPECT_THAT(j["optical_axis_rotation_rad"]["source"].get<std::string>(),
              HasSubstr("run --adapt"));
  // The next run, told to, starts from it: its first frames are already right (no adaptation).
  const Child nominal = run_linetrack("run -c " + cfg + " --json" + state + truth);
  const Child stored =
      run_linetrack("run -c " + cfg + " --json --set state.load_calibration=true" + state + truth);
  ASSERT_EQ(stored.status, 0) << stored.err;
  EXPECT_THAT(stored.err, HasSubstr("starting from the stored calibration"));
  const auto jn = nlohmann::json::parse(nominal.out);
  const auto js = nlohmann::json::parse(stored.out);
  const double e_nominal = jn["mean_path_error_mm"].get<double>();
  const double e_stored = js["mean_path_error_mm"].get<double>();
  std::printf("mean path error: nominal %.3f mm, from the stored calibration %.3f mm\n", e_nominal,
              e_stored);
  EXPECT_LT(e_stored, 0.5 * e_nominal);
  // calibrate, told to, starts from the stored set too: its file carries the rotation its dk and
  // dm were estimated with, and the stored rotation stays what run --adapt learned.
  const std::string calib_file = (dir_ / "calibrate-out.yaml").string();
  const Child calib = run_linetrack("calibrate -c " + cfg + " --json --out " + calib_file +
                                    " --set state.load_calibration=true" + state + truth);
  ASSERT_EQ(calib.status, 0) << calib.err;
  EXPECT_THAT(calib.err, HasSubstr("starting from the stored calibration"));
  const YAML::Node written = YAML::LoadFile(calib_file);
  EXPECT_DOUBLE_EQ(written["optical_axis_rotation_rad"].as<double>(), rot);
  const auto after_calib =
      nlohmann::json::parse(run_linetrack("calibration show --json -c " + cfg + state).out);
  EXPECT_DOUBLE_EQ(after_calib["optical_axis_rotation_rad"]["value"].get<double>(), rot);
  EXPECT_THAT(after_calib["time_offset_s"]["source"].get<std::string>(), HasSubstr("calibrate"));
  // Another arm: refused before anything starts (exit 2, nothing printed on stdout).
  const Child other =
      run_linetrack("run -c " + cfg + " --json --set state.load_calibration=true" + state + truth +
                    " --set robot.camera_mount.flange_to_camera_m=[0.0,0.0,0.12]");
  EXPECT_EQ(WEXITSTATUS(other.status), 2);
  EXPECT_THAT(other.err, HasSubstr("another arm or camera"));
  EXPECT_EQ(other.out, "");
  // reset: the next run starts from the nominal calibration again.
  ASSERT_EQ(run_linetrack("calibration reset -c " + cfg + state).status, 0);
  const Child after =
      run_linetrack("run -c " + cfg + " --json --set state.load_calibration=true" + state + truth);
  EXPECT_THAT(after.err, HasSubstr("no stored calibration"));
}

}  // namespace
}  // namespace linetrack::firmware
