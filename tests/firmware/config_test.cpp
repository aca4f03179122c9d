#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <sstream>

#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class ConfigTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("linetrack-config-" + std::to_string(::getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_ / "feedforward");
    std::filesystem::create_directories(dir_ / "arm");
    const std::string src = LINETRACK_SOURCE_DIR;
    paper_ = read_file(src + "/config/sim-paper.yaml");
    // What the config names relative to itself: both arms' models and the MuJoCo arm.
    for (const char* f : {"sim-paper.yaml", "sim-paper-mujoco.yaml"}) {
      std::filesystem::copy_file(src + "/config/feedforward/" + f, dir_ / "feedforward" / f);
    }
    std::filesystem::copy_file(src + "/config/arm/kr6_class.xml", dir_ / "arm" / "kr6_class.xml");
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  /// Writes the paper config with @p from replaced by @p to; returns the path.
  std::string variant(const std::string& from, const std::string& to) {
    std::string text = paper_;
    const auto pos = text.find(from);
    EXPECT_NE(pos, std::string::npos) << from;
    text.replace(pos, from.size(), to);
    const std::string path = (dir_ / "cell.yaml").string();
    std::ofstream(path) << text;
    return path;
  }
  /// 1-based line of the first occurrence of @p needle in the written file.
  static int line_of(const std::string& path, const std::string& needle) {
    std::ifstream in(path);
    std::string line;
    for (int n = 1; std::getline(in, line); ++n) {
      if (line.find(needle) != std::string::npos) {
        return n;
      }
    }
    return -1;
  }
  static std::string error_of(const std::string& path, const std::vector<std::string>& sets = {}) {
    try {
      (void)load_app_config(path, sets);
    } catch (const ConfigError& e) {
      return e.what();
    }
    return "no error";
  }

  std::filesystem::path dir_;
  std::string paper_;
};

TEST_F(ConfigTest, ShippedConfigsLoad) {
  const std::string src = LINETRACK_SOURCE_DIR;
  for (const char* name : {"sim-paper", "sim-fast"}) {
    const AppConfig c = load_app_config(src + "/config/" + name + ".yaml", {});
    EXPECT_NO_THROW((void)load_feedforward(c)) << name;
  }
}

TEST_F(ConfigTest, UnknownKeyNamesFileLineColumnAndPath) {
  const std::string p = variant("    speed_mps: 0.7 ", "    speed_mps: 0.7\n    speed_mpss: 0.9 ");
  const std::string e = error_of(p);
  EXPECT_THAT(e, HasSubstr(p + ":" + std::to_string(line_of(p, "speed_mpss")) +
                           ":5: unknown key 'cell.reference.speed_mpss'"));
}

// The speed is the controller's: the simulator's old key names the one that replaced it.
TEST_F(ConfigTest, TheMovedSpeedKeyNamesItsNewPlace) {
  const std::string p = variant("  seed: 1\n", "  seed: 1\n  speed_mps: 1.0\n");
  EXPECT_THAT(error_of(p), HasSubstr(p + ":" + std::to_string(line_of(p, "speed_mps: 1.0")) +
                                     ":3: moved key 'sim.speed_mps': it is now "
                                     "'cell.reference.speed_mps'"));
  const std::string q = variant("  seed: 1\n", "  seed: 1\n");
  EXPECT_THAT(error_of(q, {"sim.speed_mps=1.0"}),
              HasSubstr("--set sim.speed_mps=1.0: moved key 'sim.speed_mps': it is now "
                        "'cell.reference.speed_mps'"));
  EXPECT_EQ(load_app_config(q, {"cell.reference.speed_mps=1.0"}).cycle.reference.speed_mps, 1.0);
}

TEST_F(ConfigTest, MissingKeyNamesItsParent) {
  const std::string p = variant("  period_s: 0.020", "  # no period");
  const std::string e = error_of(p);
  EXPECT_THAT(e, HasSubstr(p + ":"));
  EXPECT_THAT(e, HasSubstr("missing key 'loop.period_s'"));
}

TEST_F(ConfigTest, WrongTypeNamesTheValue) {
  const std::string p = variant("period_s: 0.020", "period_s: fast");
  EXPECT_THAT(error_of(p),
              HasSubstr(p + ":" + std::to_string(line_of(p, "period_s: fast")) +
                        ":13: wrong type 'loop.period_s': expected a number, got 'fast'"));
  const std::string q = variant("focal_length_px: [1000.0, 1000.0]", "focal_length_px: 1000.0");
  EXPECT_THAT(error_of(q),
              HasSubstr("wrong type 'camera.focal_length_px': expected a list of 2 numbers"));
}

TEST_F(ConfigTest, OutOfRangeNamesTheBounds) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: -0.7");
  EXPECT_THAT(error_of(p),
              HasSubstr(":" + std::to_string(line_of(p, "speed_mps: -0.7")) +
                        ":16: out of range 'cell.reference.speed_mps': -0.7 not in [0.001, 5]"));
  const std::string q =
      variant("bandwidth_hz: [4.0, 4.0, 4.0, 6.0", "bandwidth_hz: [4.0, 4.0, 4.0, 600.0");
  EXPECT_THAT(error_of(q), HasSubstr("out of range 'sim.robot.bandwidth_hz[3]'"));
}

// auto: as many steps as fit 90 % of the image at the programmed speed (sim-paper: 114.6 mm from
// the principal row to row 574 at 0.4 m; 0.9 of it is 7.4 steps of 14 mm, 5.2 of 20 mm).
TEST_F(ConfigTest, AutoLookaheadFollowsTheSpeed) {
  const std::string p = variant("  seed: 1\n", "  seed: 1\n");
  EXPECT_EQ(load_app_config(p, {}).cycle.upper.lookahead_steps, 7U);
  EXPECT_EQ(load_app_config(p, {"cell.reference.speed_mps=1.0"}).cycle.upper.lookahead_steps, 5U);
  EXPECT_EQ(load_app_config(p, {"cell.reference.speed_mps=3.0"}).cycle.upper.lookahead_steps, 1U);
  EXPECT_EQ(load_app_config(p, {"cell.reference.speed_mps=0.01"}).cycle.upper.lookahead_steps, 63U);
  EXPECT_THAT(error_of(p, {"vision.lookahead_steps=fast"}),
              HasSubstr("wrong type 'vision.lookahead_steps': expected an integer or auto"));
}

// With time scaling the rows lie on the grid: as many as asked, the plan capped where its committed
// steps leave their reach; more than the loop takes is refused naming the key.
TEST_F(ConfigTest, TimeScalingRowsOnTheGrid) {
  const std::string p = variant("  seed: 1\n", "  seed: 1\n");  // sim-paper: 16 rows
  const AppConfig c = load_app_config(p, {"cell.reference.time_scaling=true"});
  EXPECT_EQ(c.cycle.upper.lookahead_steps, 16U);
  EXPECT_TRUE(c.cycle.upper.rows_on_grid);
  EXPECT_GT(c.cycle.upper.max_plan_speed_mps, c.cycle.upper.grid_speed_mps);
  const AppConfig at_steps =
      load_app_config(p, {"cell.reference.time_scaling=true", "vision.time_scaling_rows=0"});
  EXPECT_FALSE(at_steps.cycle.upper.rows_on_grid);
  EXPECT_EQ(load_app_config(p, {"cell.reference.time_scaling=true", "camera.every_cycles=3",
                                "identify.future_taps=4", "vision.time_scaling_rows=21"})
                .cycle.upper.lookahead_steps,
            21U);
  EXPECT_THAT(error_of(p, {"cell.reference.time_scaling=true", "camera.every_cycles=3",
                           "identify.future_taps=4", "vision.time_scaling_rows=22"}),
              HasSubstr("inconsistent value 'vision.time_scaling_rows': 22 rows with "
                        "camera.every_cycles 3 exceed the 21 the loop takes"));
  // Not in effect without time scaling: sim-paper's 16 with a camera every fifth cycle loads.
  EXPECT_EQ(load_app_config(p, {"camera.every_cycles=5", "vision.lookahead_steps=1",
                                "identify.future_taps=4", "adapt.rotation.min_equations=10"})
                .cycle.upper.lookahead_steps,
            1U);
  EXPECT_THAT(error_of(p, {"vision.time_scaling_rows=64"}),
              HasSubstr("out of range 'vision.time_scaling_rows': 64 not in [0, 63]"));
}

TEST_F(ConfigTest, InconsistentLookaheadOutsideTheImage) {
  const std::string p = variant("lookahead_steps: auto", "lookahead_steps: 12");
  const std::string e = error_of(p);
  EXPECT_THAT(e, HasSubstr(p + ":" + std::to_string(line_of(p, "lookahead_steps: 12")) +
                           ":20: inconsistent value 'vision.lookahead_steps'"));
  EXPECT_THAT(e, HasSubstr("outside the image"));
}

TEST_F(ConfigTest, CameraEveryCyclesKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  const AppConfig c = load_app_config(
      p, {"camera.every_cycles=2", "vision.lookahead_steps=3", "identify.future_taps=4"});
  EXPECT_EQ(c.cycle.upper.stride, 2U);
  EXPECT_EQ(c.sim.every_cycles, 2U);
  EXPECT_EQ(c.adapt.adaptation.rotation.stride, 2U);
  EXPECT_THAT(error_of(p, {"camera.every_cycles=0"}),
              HasSubstr("out of range 'camera.every_cycles': 0 not in [1, 16]"));
  // The look-ahead rows every 2 steps reach twice as far: 7 x 2 leaves the image; auto takes 3.
  EXPECT_THAT(error_of(p, {"camera.every_cycles=2", "vision.lookahead_steps=7"}),
              HasSubstr("inconsistent value 'vision.lookahead_steps'"));
  EXPECT_EQ(load_app_config(p, {"camera.every_cycles=2"}).cycle.upper.lookahead_steps, 3U);
  EXPECT_THAT(error_of(p, {"camera.every_cycles=2", "camera.driver=aravis"}),
              HasSubstr("inconsistent value 'camera.every_cycles': above 1 with camera.driver "
                        "aravis or v4l2 needs camera.triggered"));
  EXPECT_THAT(
      error_of(p, {"camera.every_cycles=2", "camera.driver=v4l2", "camera.triggered=true",
                   "trigger.driver=gpiod", "vision.lookahead_steps=3", "identify.future_taps=4"}),
      ::testing::Eq("no error"));
  // The shipped 50 Hz cell: rows 5 robot cycles apart, 6 x 5 within the frames kept for the
  // rotation's pairs; 13 x 5 would not be.
  const std::string fifty = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-50hz.yaml";
  EXPECT_EQ(load_app_config(fifty, {}).cycle.upper.stride, 5U);
  EXPECT_THAT(error_of(fifty, {"vision.lookahead_steps=13"}),
              HasSubstr("inconsistent value 'vision.lookahead_steps': times camera.every_cycles "
                        "must be at most 63"));
}

TEST_F(ConfigTest, AdaptiveFeedforwardKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  const AppConfig c =
      load_app_config(p, {"adapt.feedforward.enabled=true", "adapt.feedforward.window_s=9",
                          "adapt.feedforward.fault_injection.scale_candidate=2"});
  EXPECT_TRUE(c.adapt.feedforward.enabled);
  EXPECT_EQ(c.adapt.feedforward.window_s, 9.0);
  EXPECT_EQ(c.adapt.feedforward.fault_scale_candidate, 2.0);
  EXPECT_FALSE(load_app_config(p, {}).adapt.feedforward.enabled);  // off unless asked
  EXPECT_THAT(error_of(p, {"adapt.feedforward.enabled=true", "control.feedforward=false"}),
              HasSubstr("inconsistent value 'adapt.feedforward.enabled': needs "
                        "control.feedforward: true"));
  EXPECT_THAT(error_of(p, {"adapt.feedforward.enabled=true", "adapt.feedforward.window_s=1",
                           "adapt.feedforward.update_every_s=2"}),
              HasSubstr("inconsistent value 'adapt.feedforward.window_s': must hold at least"));
  // sim-paper: 20 ms, 6 + 2 taps: each part needs 98 periods (1.96 s); 4 s x 0.25 is 50.
  EXPECT_THAT(error_of(p, {"adapt.feedforward.enabled=true", "adapt.feedforward.window_s=4"}),
              HasSubstr("needs at least 98 loop periods"));
  EXPECT_THAT(error_of(p, {"adapt.feedforward.max_noise_gain=0.5"}),
              HasSubstr("out of range 'adapt.feedforward.max_noise_gain'"));
}

TEST_F(ConfigTest, CameraFlawKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  // The shipped configs carry a real camera's flaws; unset, the keys give an ideal camera.
  for (const char* shipped : {"/config/sim-paper.yaml", "/config/sim-fast.yaml"}) {
    const AppConfig s = load_app_config(std::string(LINETRACK_SOURCE_DIR) + shipped, {});
    EXPECT_LT(s.cycle.intrinsics.distortion.k1, -0.05) << shipped;
    EXPECT_FALSE(s.sim.intrinsics.distortion.none()) << shipped;
    EXPECT_NE(s.sim.intrinsics.distortion.k1, s.cycle.intrinsics.distortion.k1) << shipped;
    EXPECT_GT(s.sim.render.vignetting, 0.1) << shipped;
    EXPECT_GT(s.sim.render.illumination_gradient, 0.05) << shipped;
  }
  {
    const AppConfig ideal =
        load_app_config(p, {"camera.distortion=[0,0,0,0]", "sim.camera.distortion_error=[0,0,0,0]",
                            "sim.camera.vignetting=0", "sim.camera.illumination_gradient=0"});
    EXPECT_TRUE(ideal.cycle.intrinsics.distortion.none());
    EXPECT_TRUE(ideal.sim.intrinsics.distortion.none());
  }
  EXPECT_THAT(
      error_of(p, {"sim.camera.distortion_error=[-1,-1,0,0]", "camera.focal_length_px=[400,400]"}),
      HasSubstr("inconsistent value 'sim.camera.distortion_error'"));
  EXPECT_THAT(error_of(p, {"sim.camera.vignetting=0.99"}),
              HasSubstr("out of range 'sim.camera.vignetting'"));
  const AppConfig c = load_app_config(p, {"camera.distortion=[-0.2,0.08,0.001,-0.0005]"});
  EXPECT_EQ(c.cycle.intrinsics.distortion.k1, -0.2);
  EXPECT_EQ(c.cycle.intrinsics.distortion.k2, 0.08);
  EXPECT_EQ(c.cycle.intrinsics.distortion.p1, 0.001);
  EXPECT_EQ(c.cycle.intrinsics.distortion.p2, -0.0005);
  EXPECT_THAT(error_of(p, {"camera.distortion=[0.1,0.2]"}), HasSubstr("camera.distortion"));
  EXPECT_THAT(error_of(p, {"camera.distortion=[-2,0,0,0]"}),
              HasSubstr("out of range 'camera.distortion"));
  // Strong barrel distortion on a short focal length: the radius' image turns back inside the
  // frame (a fold): refused by name.
  EXPECT_THAT(error_of(p, {"camera.distortion=[-1,-1,0,0]", "camera.focal_length_px=[400,400]"}),
              HasSubstr("inconsistent value 'camera.distortion': the lens model does not invert"));
}

TEST_F(ConfigTest, RollingShutterKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  // Unset: a global shutter, in the controller's model and in the simulated camera.
  const AppConfig global = load_app_config(p, {});
  EXPECT_EQ(global.cycle.intrinsics.line_time_s, 0.0);
  EXPECT_EQ(global.sim.intrinsics.line_time_s, 0.0);
  // The nominal line time is the controller's and the camera's; the error the camera's alone.
  const AppConfig c =
      load_app_config(p, {"camera.line_time_s=2e-5", "sim.camera.line_time_error_s=-5e-6"});
  EXPECT_EQ(c.cycle.intrinsics.line_time_s, 2e-5);
  EXPECT_DOUBLE_EQ(c.sim.intrinsics.line_time_s, 1.5e-5);
  EXPECT_THAT(error_of(p, {"camera.line_time_s=-1e-6"}),
              HasSubstr("out of range 'camera.line_time_s'"));
  EXPECT_THAT(error_of(p, {"sim.camera.line_time_error_s=-1e-6"}),
              HasSubstr("inconsistent value 'sim.camera.line_time_error_s': camera.line_time_s "
                        "plus this error must be at least 0"));
  // 1e-4 s a row: the last of 576 rows exposed 29 ms after the stamp, after the frame of the
  // 20 ms cell is delivered (camera.latency_steps 1).
  EXPECT_THAT(error_of(p, {"camera.line_time_s=1e-4"}),
              HasSubstr("inconsistent value 'camera.line_time_s': the exposure (of the last row"));
  // The served cameras render a frame at one pose.
  EXPECT_THAT(error_of(p, {"camera.driver=aravis", "sim.gige.serve=true",
                           "sim.camera.line_time_error_s=2e-5"}),
              HasSubstr("inconsistent value 'sim.gige.serve': the served cameras render each "
                        "frame at one pose"));
}

TEST_F(ConfigTest, CoveredStretchKeyAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  // The shipped cell's cover (config/sim-paper.yaml); none when emptied.
  const AppConfig shipped = load_app_config(p, {});
  ASSERT_EQ(shipped.sim.render.gap_count, 1U);
  EXPECT_EQ(shipped.sim.render.gaps[0].begin_m, 1.05);
  EXPECT_EQ(load_app_config(p, {"sim.line.gaps_m=[]"}).sim.render.gap_count, 0U);
  const AppConfig c = load_app_config(p, {"sim.line.gaps_m=[0.3,0.34,0.5,0.52]"});
  ASSERT_EQ(c.sim.render.gap_count, 2U);
  EXPECT_EQ(c.sim.render.gaps[1].begin_m, 0.5);
  EXPECT_EQ(c.sim.render.gaps[1].end_m, 0.52);
  EXPECT_THAT(error_of(p, {"sim.line.gaps_m=[0.3,0.34,0.5]"}),
              HasSubstr("inconsistent value 'sim.line.gaps_m': must be begin, end pairs"));
  EXPECT_THAT(error_of(p, {"sim.line.gaps_m=[0.3,0.6]"}),
              HasSubstr("inconsistent value 'sim.line.gaps_m[0]': each gap must end after it"));
  EXPECT_THAT(error_of(p, {"sim.line.gaps_m=[0.3,0.34,0.32,0.36]"}),
              HasSubstr("inconsistent value 'sim.line.gaps_m[2]'"));
  EXPECT_THAT(error_of(p, {"camera.distortion=[]"}), HasSubstr("camera.distortion"));
}

TEST_F(ConfigTest, SurfaceKeysAndCrossingRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  const AppConfig plain = load_app_config(
      p, {"sim.line.crossings=[]", "sim.line.glints_per_m=0", "sim.camera.background_texture=0",
          "sim.line.texture=0", "sim.line.width_variation=0"});
  EXPECT_EQ(plain.sim.render.crossing_count, 0U);
  EXPECT_EQ(plain.sim.render.glints_per_m, 0.0);
  EXPECT_EQ(plain.sim.render.background_texture, 0.0);
  EXPECT_EQ(plain.cycle.extractor.glint_margin, 40.0);
  // The shipped cell's surface (config/sim-paper.yaml), the glint margin set.
  const AppConfig c = load_app_config(p, {"vision.glint_margin=30"});
  ASSERT_EQ(c.sim.render.crossing_count, 2U);
  EXPECT_EQ(c.sim.render.crossings[1].x_m, 0.9);
  EXPECT_NEAR(c.sim.render.crossings[1].angle_rad, -35.0 * std::numbers::pi / 180.0, 1e-12);
  EXPECT_EQ(c.sim.render.glints_per_m, 20.0);
  EXPECT_EQ(c.sim.render.background_texture, 0.05);
  EXPECT_EQ(c.sim.render.line_texture, 0.1);
  EXPECT_EQ(c.sim.render.width_variation, 0.1);
  EXPECT_EQ(c.cycle.extractor.glint_margin, 30.0);
  EXPECT_THAT(error_of(p, {"sim.line.crossings=[0.5,60,0.9]"}),
              HasSubstr("inconsistent value 'sim.line.crossings': must be x_m, angle_deg pairs"));
  EXPECT_THAT(error_of(p, {"sim.line.crossings=[0.5,5]"}),
              HasSubstr("inconsistent value 'sim.line.crossings[1]': a crossing's angle"));
  EXPECT_THAT(error_of(p, {"sim.line.crossings=[9.5,60]"}),
              HasSubstr("inconsistent value 'sim.line.crossings[0]': must lie within"));
  EXPECT_THAT(error_of(p, {"sim.line.width_variation=0.7"}),
              HasSubstr("out of range 'sim.line.width_variation'"));
}

TEST_F(ConfigTest, ElasticGearKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  const AppConfig rigid = load_app_config(p, {});
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_EQ(rigid.sim.mujoco.joint_stiffness[j], 0.0);  // rigid unless asked
  }
  const AppConfig c =
      load_app_config(p, {"sim.robot.mujoco.joint_stiffness_nm_per_rad=[3e5,3e5,1.5e5,0,0,0]",
                          "sim.robot.mujoco.joint_spring_damping_nms_per_rad=[80,80,40,0,0,0]"});
  EXPECT_EQ(c.sim.mujoco.joint_stiffness[2], 1.5e5);
  EXPECT_EQ(c.sim.mujoco.joint_spring_damping[0], 80.0);
  EXPECT_THAT(
      error_of(p, {"sim.robot.mujoco.joint_spring_damping_nms_per_rad=[0,0,0,4,0,0]"}),
      HasSubstr("inconsistent value 'sim.robot.mujoco.joint_spring_damping_nms_per_rad[3]': "
                "damps a rigid gear"));
  EXPECT_THAT(error_of(p, {"sim.robot.mujoco.joint_stiffness_nm_per_rad=[-1,0,0,0,0,0]"}),
              HasSubstr("out of range 'sim.robot.mujoco.joint_stiffness_nm_per_rad"));
}

TEST_F(ConfigTest, CameraTriggeredKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  EXPECT_TRUE(load_app_config(p, {"camera.triggered=true"}).camera.triggered);
  EXPECT_FALSE(load_app_config(p, {}).camera.triggered);
  // A GigE camera too is triggered on a wire, on its line; the served one must see the line.
  EXPECT_THAT(error_of(p, {"camera.triggered=true", "camera.driver=aravis"}),
              HasSubstr("inconsistent value 'camera.triggered': with camera.driver aravis needs "
                        "trigger.driver gpiod"));
  EXPECT_THAT(
      error_of(p, {"camera.triggered=true", "camera.driver=aravis", "trigger.driver=gpiod"}),
      HasSubstr("inconsistent value 'camera.aravis.trigger': is Software while "
                "trigger.driver is gpiod"));
  EXPECT_THAT(error_of(p, {"camera.triggered=true", "camera.driver=aravis", "trigger.driver=gpiod",
                           "camera.aravis.trigger=Off"}),
              HasSubstr("inconsistent value 'camera.aravis.trigger': is Off (free run) while "
                        "camera.triggered"));
  EXPECT_THAT(error_of(p, {"camera.triggered=true", "camera.driver=aravis", "trigger.driver=gpiod",
                           "camera.aravis.trigger=Line1", "sim.gige.serve=true"}),
              HasSubstr("inconsistent value 'camera.triggered': with sim.gige.serve needs "
                        "sim.gige.gpio_sim_dir"));
  EXPECT_THAT(error_of(p, {"camera.driver=aravis", "sim.gige.serve=true",
                           "sim.gige.gpio_sim_dir=/sys/devices/platform/gpio-sim.0/gpiochip1"}),
              HasSubstr("inconsistent value 'sim.gige.gpio_sim_dir': wires the served camera's "
                        "trigger input Line1: needs camera.aravis.trigger: Line1"));
  EXPECT_THAT(error_of(p, {"sim.gige.trigger_line=2", "sim.gige.strobe_line=2"}),
              HasSubstr("inconsistent value 'sim.gige.strobe_line': must differ"));
  const AppConfig g =
      load_app_config(p, {"camera.triggered=true", "camera.driver=aravis", "trigger.driver=gpiod",
                          "camera.aravis.trigger=Line1", "sim.gige.serve=true",
                          "sim.gige.gpio_sim_dir=/sys/devices/platform/gpio-sim.0/gpiochip1",
                          "sim.gige.strobe_line=1", "sim.gige.strobe_delay_s=0.003"});
  EXPECT_EQ(g.camera.gige.strobe_line, 1);
  EXPECT_EQ(g.camera.gige.strobe_delay, std::chrono::milliseconds(3));
  // A V4L2 camera is triggered on a wire; the served one must see the line.
  EXPECT_THAT(error_of(p, {"camera.triggered=true", "camera.driver=v4l2"}),
              HasSubstr("inconsistent value 'camera.triggered': with camera.driver v4l2 needs "
                        "trigger.driver gpiod"));
  EXPECT_THAT(error_of(p, {"camera.triggered=true", "camera.driver=v4l2", "sim.v4l2.serve=true",
                           "trigger.driver=gpiod"}),
              HasSubstr("inconsistent value 'camera.triggered': with sim.v4l2.serve needs "
                        "sim.v4l2.gpio_sim_dir"));
  const AppConfig v = load_app_config(
      p,
      {"camera.triggered=true", "camera.driver=v4l2", "sim.v4l2.serve=true", "trigger.driver=gpiod",
       "sim.v4l2.gpio_sim_dir=/sys/devices/platform/gpio-sim.0/gpiochip1", "sim.v4l2.strobe_line=1",
       "sim.v4l2.stamp_shift_slots=-1", "camera.stamp_delay_s=0.001"});
  EXPECT_FALSE(v.camera.v4l2.tie_to_grid);  // the loop's pulses tie the frames
  EXPECT_EQ(v.camera.v4l2.stamp_delay, std::chrono::milliseconds(1));
  EXPECT_EQ(v.camera.v4l2_output.strobe_line, 1);
  EXPECT_EQ(v.camera.v4l2_output.stamp_shift_slots, -1);
  EXPECT_TRUE(load_app_config(p, {"camera.driver=v4l2"}).camera.v4l2.tie_to_grid);
  EXPECT_THAT(error_of(p, {"sim.v4l2.strobe_line=0"}),
              HasSubstr("inconsistent value 'sim.v4l2.strobe_line': must differ"));
  // The frame's step is its exposure stamp on the grid: offset + strobe below half a period.
  EXPECT_THAT(error_of(p, {"camera.triggered=true", "trigger.offset_s=0.009"}),
              HasSubstr("inconsistent value 'trigger.offset_s': plus the strobe's delay"));
  EXPECT_THAT(error_of(p, {"camera.triggered=true", "trigger.exposure_delay_s=0.0095",
                           "trigger.offset_s=0.001"}),
              HasSubstr("inconsistent value 'trigger.offset_s': plus the strobe's delay (or "
                        "trigger.exposure_delay_s)"));
  EXPECT_EQ(load_app_config(p, {"trigger.exposure_delay_s=0.003"}).trigger.sim.exposure_delay,
            std::chrono::milliseconds(3));
  // The pulse's event must be complete before its frame is due (latency 1 x 20 ms).
  EXPECT_THAT(error_of(p, {"camera.triggered=true", "trigger.strobe_window_s=0.019",
                           "trigger.driver=gpiod"}),
              HasSubstr("inconsistent value 'trigger.strobe_window_s': plus "
                        "trigger.edge_delivery_s must be at most camera.latency_steps"));
  // Through RSI the frames are tied by their pulse's slot: accepted.
  const std::string rsi = std::string(LINETRACK_SOURCE_DIR) + "/config/rsi-50hz.yaml";
  EXPECT_TRUE(load_app_config(rsi, {"camera.triggered=true"}).camera.triggered);
}

TEST_F(ConfigTest, InconsistentLinePoints) {
  const std::string p = variant("[0.1, 0.0], [0.15, 0.0]", "[0.1, 0.0], [0.05, 0.0]");
  EXPECT_THAT(error_of(p), HasSubstr("inconsistent value 'sim.line.points[7]': x must increase"));
  const std::string q = variant("end_m: 1.35", "end_m: 1.65");
  EXPECT_THAT(error_of(q), HasSubstr("inconsistent value 'sim.line.points': the line must cover"));
}

TEST_F(ConfigTest, InconsistentTimeOffsetBeyondTheFrameLatency) {
  const std::string p = variant("time_offset_s: 0.0", "time_offset_s: 0.025");
  EXPECT_THAT(error_of(p), HasSubstr("inconsistent value 'sim.truth.time_offset_s'"));
}

TEST_F(ConfigTest, OverridesAreValidatedLikeTheFile) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  const AppConfig c = load_app_config(
      p, {"cell.reference.speed_mps=0.8", "sim.seed=5", "sim.line.points=[[-1, 0], [3, 0.01]]"});
  EXPECT_EQ(c.cycle.reference.speed_mps, 0.8);
  EXPECT_EQ(c.sim.seed, 5U);
  EXPECT_EQ(c.sim.line_points.size(), 2U);
  EXPECT_THAT(error_of(p, {"cell.reference.speed_mps=abc"}),
              HasSubstr("--set cell.reference.speed_mps=abc: wrong type "
                        "'cell.reference.speed_mps'"));
  EXPECT_THAT(error_of(p, {"cell.reference.speed_mps=9"}),
              HasSubstr("--set cell.reference.speed_mps=9: out of range "
                        "'cell.reference.speed_mps'"));
  EXPECT_THAT(error_of(p, {"sim.sped_mps=1"}),
              HasSubstr("--set sim.sped_mps=1: unknown key 'sim.sped_mps'"));
  EXPECT_THAT(error_of(p, {"loop.period_s.x=1"}), HasSubstr("--set loop.period_s.x=1: wrong type"));
  EXPECT_THAT(error_of(p, {"noequals"}), HasSubstr("--set noequals: expected key.path=value"));
}

TEST_F(ConfigTest, RequiredKeysOfTheIssueExist) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  EXPECT_NO_THROW((void)load_app_config(
      p, {"loop.period_s=0.02", "sim.seed=3", "cell.reference.speed_mps=0.7",
          "sim.truth.time_offset_s=0.01", "sim.truth.optical_axis_rotation_rad=0.015",
          "sim.truth.scale_error=0.003", "sim.camera.noise_sigma=2"}));
}

TEST_F(ConfigTest, FeedforwardFileIsCheckedAgainstTheLoop) {
  const std::string p = variant("period_s: 0.020", "period_s: 0.018");
  const AppConfig c = load_app_config(p, {});
  try {
    (void)load_feedforward(c);
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("feedforward/sim-paper-mujoco.yaml:"));
    EXPECT_THAT(e.what(), HasSubstr("inconsistent value 'period_s'"));
  }
}

// The look-ahead of time scaling and the adaptive feedforward's windows are sized from
// identify.*'s taps before the model is read: a model of other taps is refused where they are
// used, naming the model file, its key and the --set that fits it; the fixed profile takes it.
TEST_F(ConfigTest, AModelOfOtherTapsThanIdentifysIsRefusedWhereTheyAreUsed) {
  const std::string cfg = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-fast.yaml";
  const std::string per_joint =
      "control.feedforward_file=feedforward/sim-fast-mujoco-per-joint.yaml";
  const auto error_loading = [&](const std::vector<std::string>& sets) -> std::string {
    const AppConfig c = load_app_config(cfg, sets);
    try {
      (void)load_feedforward(c);
    } catch (const ConfigError& e) {
      return e.what();
    }
    return "no error";
  };
  EXPECT_EQ(error_loading({per_joint}), "no error");  // the fixed profile
  const std::string scaled = error_loading({per_joint, "cell.reference.time_scaling=true"});
  EXPECT_THAT(scaled, HasSubstr("feedforward/sim-fast-mujoco-per-joint.yaml:"));
  EXPECT_THAT(scaled, HasSubstr("inconsistent value 'future_taps'"));
  EXPECT_THAT(scaled, HasSubstr("--set identify.future_taps=16"));
  EXPECT_EQ(
      error_loading({per_joint, "cell.reference.time_scaling=true", "identify.future_taps=16"}),
      "no error");
  const std::string adapted =
      error_loading({per_joint, "adapt.feedforward.enabled=true", "adapt.feedforward.window_s=12",
                     "adapt.feedforward.update_every_s=6", "identify.future_taps=16"});
  EXPECT_THAT(adapted, HasSubstr("inconsistent value 'cross_taps'"));
  EXPECT_THAT(adapted, HasSubstr("--set identify.past_taps=2 --set identify.cross_taps=0"));
  EXPECT_EQ(error_loading({per_joint, "adapt.feedforward.enabled=true",
                           "adapt.feedforward.window_s=12", "adapt.feedforward.update_every_s=6",
                           "identify.future_taps=16", "identify.cross_taps=0"}),
            "no error");
  EXPECT_EQ(error_loading({"cell.reference.time_scaling=true", "adapt.feedforward.enabled=true",
                           "adapt.feedforward.window_s=12", "adapt.feedforward.update_every_s=6"}),
            "no error");  // the shipped model
}

TEST_F(ConfigTest, SectionsKeysAndValuesThatWouldSilentlyMeanDefaults) {
  const std::string p = variant("  seed: 1\n", "  seed: 1\n");
  EXPECT_THAT(error_of(p, {"sim.truth=5"}),
              HasSubstr("wrong type 'sim.truth': expected a mapping"));
  EXPECT_THAT(error_of(p, {"sim.truth="}), HasSubstr("empty value for 'sim.truth'"));
  EXPECT_THAT(error_of(p, {"sim.truth.time_offset_s.=1"}), HasSubstr("empty key segment"));
  EXPECT_THAT(error_of(p, {"control.feedforward_file=."}), HasSubstr("no error"));
  const AppConfig c = load_app_config(p, {"control.feedforward_file=."});
  try {
    (void)load_feedforward(c);
    FAIL() << "a directory was read as a model";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("cannot read"));
  }
  // (variant() rewrites the same file: this one last)
  const std::string q = variant("    speed_mps: 0.7 ", "    speed_mps: 0.7\n    speed_mps: 0.9 ");
  EXPECT_THAT(error_of(q), HasSubstr(":" + std::to_string(line_of(q, "speed_mps: 0.9")) +
                                     ":5: duplicate key 'cell.reference.speed_mps'"));
}

TEST_F(ConfigTest, SyntaxErrorIsLocated) {
  const std::string p = variant("loop:\n", "loop:\n  period_s: [0.02\n");
  EXPECT_THAT(error_of(p), HasSubstr(p + ":"));
  EXPECT_THAT(error_of(p), HasSubstr("syntax error"));
}

// The executable: exit code 2, one message, and nothing started (no CSV written).
TEST_F(ConfigTest, ExecutableExitsWithCode2AndStartsNothing) {
  const std::string p = variant("  seed: 1\n", "  seed: 1\n  bogus: 1\n");
  const std::string csv = (dir_ / "out.csv").string();
  const std::string err = (dir_ / "err.txt").string();
  const std::string cmd =
      std::string(LINETRACK_BINARY) + " run -c " + p + " --csv " + csv + " 2>" + err;
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 2);
  EXPECT_FALSE(std::filesystem::exists(csv));
  const std::string msg = read_file(err);
  EXPECT_THAT(msg, HasSubstr("unknown key 'sim.bogus'"));
  EXPECT_EQ(std::count(msg.begin(), msg.end(), '\n'), 1) << msg;
}

// The CANopen robot interface: its keys are validated like the rest, it needs the wall clock,
// and without SocketCAN (this host's kernel) it refuses to start, naming the interface.
TEST_F(ConfigTest, CanopenRobotInterfaceKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  EXPECT_THAT(error_of(p, {"robot.interface=ethercat"}),
              HasSubstr("'ethercat' is not one of: sim, canopen"));
  EXPECT_THAT(error_of(p, {"robot.interface=canopen", "robot.canopen.node_ids=[1, 2, 3, 4, 5, 5]"}),
              HasSubstr("robot.canopen.node_ids"));
  EXPECT_THAT(error_of(p, {"robot.interface=canopen", "robot.canopen.heartbeat_timeout_ms=40"}),
              HasSubstr("must exceed robot.canopen.heartbeat_ms"));
  // A drive ramp steeper than a joint can follow would itself break the limits.
  EXPECT_THAT(error_of(p, {"robot.interface=canopen", "robot.canopen.quick_stop_decel_rad_s2=30"}),
              HasSubstr("robot.canopen.quick_stop_decel_rad_s2"));
  EXPECT_THAT(error_of(p, {"robot.interface=canopen",
                           "robot.canopen.setpoint_loss.extrapolation_periods=300"}),
              HasSubstr("robot.canopen.setpoint_loss.extrapolation_periods"));
  // The synchronous window: after the TPDO deadline (the setpoint goes out after the reports),
  // short of the next SYNC (a late report must be told from the next one).
  EXPECT_THAT(error_of(p, {"robot.interface=canopen", "robot.canopen.sync_window_fraction=0.5"}),
              HasSubstr("robot.canopen.sync_window_fraction': must exceed "
                        "robot.canopen.tpdo_deadline_fraction"));
  EXPECT_THAT(error_of(p, {"robot.interface=canopen", "robot.canopen.sync_window_fraction=0.96"}),
              HasSubstr("robot.canopen.sync_window_fraction"));
  EXPECT_THAT(error_of(p, {"robot.interface=canopen", "loop.period_s=0.002",
                           "robot.canopen.sync_window_fraction=0.95"}),
              HasSubstr("leaves less than 0.2 ms of loop.period_s"));
  const AppConfig c = load_app_config(
      p, {"robot.interface=canopen", "robot.canopen.gear_ratio=[100, 100, 80, 50, 50, 50]"});
  EXPECT_EQ(c.robot_interface, RobotInterfaceKind::kCanopen);
  EXPECT_EQ(c.canopen.master.gear_ratio[2], 80.0);
  EXPECT_EQ(c.canopen.master.period, c.cycle.period);
  EXPECT_EQ(c.canopen.master.extrapolation_periods, 2);
  EXPECT_EQ(c.canopen.master.sync_window_fraction, 0.8);
  EXPECT_EQ(c.canopen.master.quick_stop_decel_rad_s2, 8.0);
  EXPECT_EQ(c.canopen.master.inject_jump_at_cycle, -1);  // fault injection off by default
  // The defence in depth checks against the robot's own limits.
  EXPECT_EQ(c.canopen.master.velocity_max[5], c.cycle.limits.velocity_max[5]);
  EXPECT_EQ(c.canopen.master.position_min[0], c.cycle.limits.position_min[0]);
  const std::string err = (dir_ / "err.txt").string();
  auto run = [&](const std::string& args) {
    const int status = std::system(
        (std::string(LINETRACK_BINARY) + " run -c " + p + " " + args + " >/dev/null 2>" + err)
            .c_str());
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  };
  EXPECT_EQ(run("--set robot.interface=canopen"), 2);
  EXPECT_THAT(read_file(err), HasSubstr("use run --realtime"));
  EXPECT_EQ(run("--realtime --set robot.interface=canopen --set robot.canopen.interface=vcan7"), 1);
  EXPECT_THAT(read_file(err), ::testing::ContainsRegex("CAN interface 'vcan7'"));
}

TEST_F(ConfigTest, TriggerKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  EXPECT_THAT(error_of(p, {"trigger.driver=gpio"}), HasSubstr("'gpio' is not one of: sim, gpiod"));
  EXPECT_THAT(error_of(p, {"trigger.pulse_width_s=0.02"}), HasSubstr("trigger.pulse_width_s"));
  EXPECT_THAT(error_of(p, {"trigger.strobe_window_s=0.001", "trigger.sim.strobe_delay_s=0.0015"}),
              HasSubstr("trigger.sim.strobe_delay_s"));
  EXPECT_THAT(error_of(p, {"trigger.strobe_line=-2"}), HasSubstr("trigger.strobe_line"));
  const AppConfig c = load_app_config(p, {"trigger.driver=gpiod", "trigger.chip=gpio-sim.0-node0",
                                          "trigger.strobe_line=3", "trigger.pulse_width_s=0.002"});
  EXPECT_EQ(c.trigger.kind, TriggerKind::kGpiod);
  EXPECT_EQ(c.trigger.gpiod.chip, "gpio-sim.0-node0");
  EXPECT_EQ(c.trigger.gpiod.strobe_line, 3);
  EXPECT_EQ(c.trigger.gpiod.pulse_width, std::chrono::milliseconds(2));
  // No GPIO chip here (the host kernel has no GPIO): refused by name with exit 2.
  const std::string err = (dir_ / "err.txt").string();
  const int status = std::system(
      (std::string(LINETRACK_BINARY) + " trigger-test -c " + p +
       " --set trigger.driver=gpiod --set trigger.chip=nochip7 --count 3 >/dev/null 2>" + err)
          .c_str());
  EXPECT_EQ(WIFEXITED(status) ? WEXITSTATUS(status) : -1, 2);
  EXPECT_THAT(read_file(err), HasSubstr("GPIO chip 'nochip7': cannot open"));
}

// The camera keys: validated like the rest; a real camera with the simulated arm, a served cell
// without its driver, and the cameras on the virtual clock are refused by name. Nothing here
// touches Aravis (no network namespace needed): every refusal comes before a camera is opened.
// No helper thread that does library or network work may run at or above the loop
// (docs/threads.md): each priority key is refused by name when it would, and its default lies
// below loop.priority.
TEST_F(ConfigTest, HelperThreadPrioritiesStayBelowTheLoop) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  const std::vector<std::string> gige = {"camera.driver=aravis", "sim.gige.serve=true",
                                         "loop.priority=80"};
  const std::vector<std::string> v4l2 = {"camera.driver=v4l2", "sim.v4l2.serve=true",
                                         "loop.priority=80"};
  auto with = [](std::vector<std::string> sets, const std::string& extra) {
    sets.push_back(extra);
    return sets;
  };
  for (const char* key : {"camera.aravis.trigger_priority", "camera.aravis.stream_priority"}) {
    for (const char* value : {"=80", "=90"}) {
      EXPECT_THAT(error_of(p, with(gige, std::string(key) + value)),
                  AllOf(HasSubstr(key), HasSubstr("must be below loop.priority")))
          << key << value;
    }
    EXPECT_NO_THROW((void)load_app_config(p, with(gige, std::string(key) + "=79"))) << key;
  }
  EXPECT_THAT(
      error_of(p, with(v4l2, "camera.v4l2.capture_priority=80")),
      AllOf(HasSubstr("camera.v4l2.capture_priority"), HasSubstr("must be below loop.priority")));
  const AppConfig a = load_app_config(p, gige);
  EXPECT_LT(a.camera.aravis.trigger_priority, a.executive.priority);
  EXPECT_LT(a.camera.aravis.stream_priority, a.executive.priority);
  const AppConfig v = load_app_config(p, v4l2);
  EXPECT_LT(v.camera.v4l2.priority, v.executive.priority);
}

TEST_F(ConfigTest, CameraKeysAndRefusals) {
  const std::string p = variant("speed_mps: 0.7", "speed_mps: 0.7");
  EXPECT_THAT(error_of(p, {"camera.driver=usb"}),
              HasSubstr("'usb' is not one of: sim, aravis, v4l2"));
  EXPECT_THAT(
      error_of(p, {"sim.gige.serve=true"}),
      HasSubstr("'sim.gige.serve': serves a GigE Vision camera: needs camera.driver: aravis"));
  EXPECT_THAT(error_of(p, {"sim.v4l2.serve=true"}), HasSubstr("'sim.v4l2.serve'"));
  // A real camera with the simulated arm: refused by the commands that move the arm, before a
  // camera is opened (trigger-test needs no robot and takes it).
  for (const std::string driver : {"aravis", "v4l2"}) {
    const std::string err = ::testing::TempDir() + "/real_camera.err";
    const int status =
        std::system((std::string(LINETRACK_BINARY) + " run -c " + p +
                     " --realtime --set camera.driver=" + driver + " >/dev/null 2>" + err)
                        .c_str());
    EXPECT_EQ(WIFEXITED(status) ? WEXITSTATUS(status) : -1, 2) << driver;
    EXPECT_THAT(read_file(err), HasSubstr("a real camera does not see the simulated arm's cable"));
    EXPECT_THAT(read_file(err),
                HasSubstr(driver == "aravis" ? "sim.gige.serve: true" : "sim.v4l2.serve: true"));
  }
  EXPECT_THAT(error_of(p, {"camera.driver=v4l2", "sim.v4l2.serve=true",
                           "camera.v4l2.controls=0x00f0f001=2"}),
              HasSubstr("'0x00f0f001=2' is not 'id:value'"));
  EXPECT_THAT(
      error_of(p, {"camera.driver=v4l2", "sim.v4l2.serve=true", "camera.v4l2.pixel_format=RGB3"}),
      HasSubstr("'RGB3' is not one of: GREY, YUYV"));
  EXPECT_THAT(error_of(p, {"camera.driver=v4l2", "sim.v4l2.serve=true", "sim.v4l2.skip_ticks=7,x"}),
              HasSubstr("'x' is not a tick"));
  EXPECT_THAT(error_of(p, {"camera.driver=aravis", "sim.gige.serve=true", "trigger.driver=gpiod"}),
              HasSubstr("camera.aravis.trigger"));
  const AppConfig c =
      load_app_config(p, {"camera.driver=v4l2", "sim.v4l2.serve=true",
                          "camera.v4l2.controls=0x00f0f001:2,37:-1", "sim.v4l2.skip_ticks=33,7"});
  ASSERT_EQ(c.camera.v4l2.controls.size(), 2U);
  EXPECT_EQ(c.camera.v4l2.controls[0].first, 0x00f0f001U);
  EXPECT_EQ(c.camera.v4l2.controls[1].second, -1);
  EXPECT_EQ(c.camera.v4l2_output.skip_ticks, (std::vector<std::int64_t>{7, 33}));
  EXPECT_EQ(c.camera.aravis.frame_retention, c.cycle.period);
  const std::string err = (dir_ / "err.txt").string();
  const int status =
      std::system((std::string(LINETRACK_BINARY) + " run -c " + p +
                   " --set camera.driver=v4l2 --set sim.v4l2.serve=true >/dev/null 2>" + err)
                      .c_str());
  EXPECT_EQ(WIFEXITED(status) ? WEXITSTATUS(status) : -1, 2);
  EXPECT_THAT(read_file(err), HasSubstr("camera.driver: v4l2 streams in real time"));
  // No V4L2 in this host's kernel: the device is refused by name, exit 1, nothing started.
  const int s2 = std::system((std::string(LINETRACK_BINARY) + " run -c " + p +
                              " --realtime --set camera.driver=v4l2 --set sim.v4l2.serve=true "
                              "--set camera.v4l2.device=/dev/video77 >/dev/null 2>" +
                              err)
                                 .c_str());
  EXPECT_EQ(WIFEXITED(s2) ? WEXITSTATUS(s2) : -1, 1);
  EXPECT_THAT(read_file(err), HasSubstr("V4L2 device '/dev/video77': cannot open"));
}

}  // namespace
}  // namespace linetrack::firmware
