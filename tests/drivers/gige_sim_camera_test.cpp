// The simulated cell's GigE Vision camera wired to a trigger line (sim.gige.gpio_sim_dir): its
// trigger input reads the line's level where gpio-sim has it (here a directory of the same
// files, written by the test as the loop's GPIO trigger would drive the wire; the real gpio-sim
// in the emulated target, docs/target.md), and the loop's Aravis driver reads its frames over
// GVCP/GVSP on loopback with TriggerSource Line1. Part of drivers_aravis_tests: only in a
// private network namespace with loopback alone.
#include "linetrack/drivers/sim/gige_sim_camera.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>

#include "linetrack/drivers/camera/aravis_camera.hpp"
#include "linetrack/drivers/camera/frame_tag.hpp"
#include "linetrack/drivers/clock.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::drivers::sim {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

void put(const fs::path& file, const std::string& text) { std::ofstream(file) << text; }

std::string get(const fs::path& file) {
  std::ifstream in(file);
  std::string s;
  std::getline(in, s);
  return s;
}

struct Wire {
  Wire() {
    char tmpl[] = "/tmp/linetrack-gpiosim-XXXXXX";
    dir = mkdtemp(tmpl);
    fs::create_directories(dir / "sim_gpio0");
    fs::create_directories(dir / "sim_gpio1");
    put(dir / "sim_gpio0" / "value", "0\n");
    put(dir / "sim_gpio1" / "pull", "");
  }
  ~Wire() { fs::remove_all(dir); }
  void level(bool high) const { put(dir / "sim_gpio0" / "value", high ? "1\n" : "0\n"); }
  fs::path dir;
};

firmware::AppConfig paper() {
  return firmware::load_app_config(
      std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml",
      // The ideal image: these tests are the wire's and the stream's; the shipped camera's
      // flaws (lens table, per-pixel light) slow the full-frame render (under ASan and load a
      // slot's frame came late and twice).
      {"sim.gige.serve=true", "camera.driver=aravis", "camera.aravis.trigger=Line1",
       "camera.distortion=[0,0,0,0]", "sim.camera.distortion_error=[0,0,0,0]",
       "sim.camera.vignetting=0", "sim.camera.illumination_gradient=0"});
}

// A camera on a wire exposes on the wire's edges and on nothing else: each frame answers the
// edge of its own slot (the truth tag), the slots without an edge give no frame, and the strobe
// marks each exposure.
TEST(GigeSimCamera, AWiredCameraExposesOnTheEdgesOfItsTriggerLineAndOnNothingElse) {
  const Wire wire;
  firmware::AppConfig c = paper();
  c.camera.gige.gpio_sim_dir = wire.dir.string();
  c.camera.gige.trigger_line = 0;
  c.camera.gige.strobe_line = 1;
  c.camera.gige.priority = 0;
  SimCell cell(c.sim, firmware::start_joints(c));
  GigeSimCamera served(cell, c.camera.gige);
  AravisCameraConfig a = c.camera.aravis;
  a.device = GigeSimCamera::address();
  a.trigger_priority = 0;
  a.stream_priority = 0;
  AravisCamera camera(a);

  const MonotonicClock clock;
  const std::chrono::nanoseconds period = c.sim.period;
  // The fake camera's stream starts a few of its polls after the acquisition start.
  const std::chrono::nanoseconds epoch = clock.now() + 300ms;
  cell.set_epoch(epoch);
  camera.start(epoch, period);
  // Edges in every slot but those of ticks 0 (the input may start reading after it), 5, 6 and 13.
  const std::set<std::int64_t> quiet{0, 5, 6, 13};
  constexpr std::int64_t kSlots = 30;
  std::set<std::int64_t> edged;
  std::map<std::int64_t, int> tagged;  // tick -> frames with that tag
  int untagged = 0;
  const auto take = [&] {
    FrameInfo info;
    while (camera.try_take_frame_rt(info) == DriverStatus::kOk) {
      const std::int64_t tag = read_frame_tag(camera.row_rt(0));
      tag >= 0 ? ++tagged[tag] : ++untagged;
    }
  };
  for (std::int64_t k = 0; k < kSlots + 3; ++k) {
    const std::chrono::nanoseconds slot = epoch + k * period;
    sleep_until_monotonic(slot);
    cell.advance_rt();  // the arm moves on: the previous slot's exposure can be rendered
    if (k < kSlots && quiet.count(k) == 0) {
      sleep_until_monotonic(slot + 1ms);
      wire.level(true);
      edged.insert(k);
      take();
      sleep_until_monotonic(slot + 8ms);
      wire.level(false);
    }
    // Taken every 2 ms (the triple buffer keeps the newest only).
    for (std::chrono::nanoseconds t = clock.now(); t < slot + period - 2ms; t = clock.now()) {
      take();
      sleep_until_monotonic(t + 2ms);
    }
  }
  camera.stop();
  const GigeSimCameraStats s = served.stats();
  // The input polls the level: under load it can miss a pulse (never see one that was not).
  EXPECT_LE(s.triggers, edged.size());
  // A dark frame only where the camera counted one (its exposure gone from the cell's feed).
  EXPECT_LE(static_cast<std::uint64_t>(untagged), s.blank);
  // A loaded machine may lose a frame on loopback or take an edge too late (the fake camera's
  // thread busy); never a frame for a slot without its edge, never two for one.
  std::size_t answered = 0;
  for (const auto& [tick, n] : tagged) {
    EXPECT_EQ(edged.count(tick), 1U) << "a frame for tick " << tick << ", which had no edge";
    EXPECT_EQ(n, 1) << "tick " << tick;
    answered += edged.count(tick);
  }
  const CameraStats cs = camera.stats();
  std::ostringstream missing;
  for (const std::int64_t k : edged) {
    if (tagged.count(k) == 0) {
      missing << ' ' << k;
    }
  }
  std::ostringstream report;
  report << "of " << edged.size() << " edges; none for" << missing.str() << "; seen " << s.triggers
         << ", served " << s.frames << " (blank " << s.blank << ", edges not taken " << s.missed
         << "), driver: " << cs.frames << " frames, " << cs.overwritten << " overwritten, "
         << cs.dropped << " dropped";
  // Every edge is accounted for, however slow the machine (under ASan and load the readout fell
  // behind and dropped 14 of 26): the input saw it or missed it; the camera read it out, dropped
  // it (two behind) or still held it when the stream stopped (two pending, one being read out);
  // each frame sent reached the driver, is in its counts, or was on its way at the stop. No
  // share of the edges is asserted: that is the machine's speed, not the wire's behaviour.
  constexpr std::uint64_t kHeldAtStop = 3;
  ASSERT_GE(answered, 1U) << report.str();
  const std::uint64_t read_out = s.frames + s.blank + s.missed;
  ASSERT_LE(read_out, s.triggers) << "more exposures read out or dropped than seen; "
                                  << report.str();
  EXPECT_LE(s.triggers - read_out, kHeldAtStop) << "exposures lost in the camera; " << report.str();
  const std::uint64_t lost = cs.dropped + cs.overwritten + cs.incomplete + cs.timeouts;
  EXPECT_LE(s.frames, answered + lost + kHeldAtStop) << "frames lost unseen; " << report.str();
  EXPECT_EQ(s.strobes, s.triggers);  // one exposure, strobed, per edge
  EXPECT_EQ(get(wire.dir / "sim_gpio1" / "pull"), "pull-down");
}

// The wired camera has no software trigger to offer: a controller asking for one is refused by
// name at set-up, as by a camera whose trigger is its line.
TEST(GigeSimCamera, AWiredCameraOffersLine1AndNoSoftwareTrigger) {
  const Wire wire;
  firmware::AppConfig c = paper();
  c.camera.gige.gpio_sim_dir = wire.dir.string();
  SimCell cell(c.sim, firmware::start_joints(c));
  GigeSimCamera served(cell, c.camera.gige);
  AravisCameraConfig a = c.camera.aravis;
  a.device = GigeSimCamera::address();
  a.trigger = "Software";
  try {
    AravisCamera camera(a);
    FAIL() << "the wired camera accepted a software trigger";
  } catch (const CameraError& e) {
    EXPECT_NE(std::string(e.what()).find("trigger 'Software'"), std::string::npos) << e.what();
  }
}

TEST(GigeSimCamera, AMissingTriggerInputIsRefusedByItsFile) {
  firmware::AppConfig c = paper();
  c.camera.gige.gpio_sim_dir = "/nonexistent/gpio-sim";
  SimCell cell(c.sim, firmware::start_joints(c));
  try {
    GigeSimCamera served(cell, c.camera.gige);
    FAIL() << "started without its trigger input";
  } catch (const CameraError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/gpio-sim/sim_gpio0/value"),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace linetrack::drivers::sim
