// `linetrack run` closed on frames that crossed real GVCP/GVSP: the simulated cell served as
// Aravis' fake GigE Vision camera on 127.0.0.1, read by the Aravis driver, on the wall clock.
// Runs only in a private network namespace with loopback alone (ctest starts it under
// `unshare -n`); main() refuses otherwise. Every allocator call of the loop thread is counted
// by the allocation probe (alloc_probe.hpp): the camera's side of the loop must not allocate.
#include <gtest/gtest.h>
#include <ifaddrs.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "alloc_probe.hpp"
#include "linetrack/firmware/sim_session.hpp"

namespace linetrack::firmware {
namespace {

// Nothing here depends on the machine's speed: a loaded machine (or a sanitizer build) delays
// the software triggers on their way to the emulated camera, and the driver drops the frames
// whose camera stamp does not fit their trigger. That raises the drop count and may end the run
// in a controlled stop (vision lost), never the count of frames used for another slot, which
// must be 0 by construction. How well the line is followed is checked when the vision held.

/// The standard output of @p cmd (run by the shell) and its wait status.
std::string output_of(const std::string& cmd, int& status) {
  FILE* p = popen(cmd.c_str(), "r");
  if (p == nullptr) {
    status = -1;
    return {};
  }
  std::string out;
  char buf[65536];
  while (std::fgets(buf, sizeof buf, p) != nullptr) {
    out += buf;
  }
  status = pclose(p);
  return out;
}

// Under AddressSanitizer the emulated camera's one thread renders a frame in ~10 ms before it
// reads the next software trigger, so every exposure comes later than camera.max_stamp_error_s
// after its trigger and the driver refuses the frame, as it must (counted stamp_rejected; seen
// in CI: 0 used, 7 refused of 12). There the check is that frames reached the driver and none
// was used for another slot; in the release build the loop must have used frames.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif

/// Frames came: used by the loop (release), or at least delivered to the driver (sanitizers).
void expect_frames(const RunSummary& s) {
  ASSERT_TRUE(s.camera.has_value());
  const drivers::CameraStats& k = s.camera->stats;
  if (kSanitized) {
    EXPECT_GT(s.frames + k.stamp_rejected + k.timeouts + k.incomplete, 0U);
  } else {
    EXPECT_GT(s.frames, 0U);
  }
}

AppConfig gige_config(const std::vector<std::string>& extra = {}) {
  std::vector<std::string> sets = {"camera.driver=aravis", "sim.gige.serve=true"};
  sets.insert(sets.end(), extra.begin(), extra.end());
  return load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", sets);
}

RunSummary run(const AppConfig& c) {
  SimSession session(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false);
  RealtimeOptions ro;
  ro.executive = c.executive;
  return session.run_realtime(RunOptions{}, ro, nullptr);
}

void print(const char* name, const RunSummary& s) {
  std::printf(
      "%s: %llu cycles, %llu frames (age 1/2/3+: %llu/%llu/%llu, longest gap %llu), %llu skipped "
      "slots, mean path error %.4f mm, max %.3f mm\n",
      name, static_cast<unsigned long long>(s.cycles), static_cast<unsigned long long>(s.frames),
      static_cast<unsigned long long>(s.frame_age_steps[1]),
      static_cast<unsigned long long>(s.frame_age_steps[2]),
      static_cast<unsigned long long>(s.frame_age_steps[3]),
      static_cast<unsigned long long>(s.max_frame_gap_cycles),
      static_cast<unsigned long long>(s.skipped_slots), s.mean_path_error_mm, s.max_path_error_mm);
  if (s.camera) {
    const drivers::CameraStats& k = s.camera->stats;
    std::printf(
        "  camera: %llu complete, %llu incomplete, %llu timed out, %llu dropped, %llu late, "
        "%llu missing packets; served %llu (%llu blank) of %llu triggers; trigger->exposure "
        "%.0f us mean, %.0f us max; %llu stamp-rejected; %llu misassociated, %llu untagged\n",
        static_cast<unsigned long long>(k.frames), static_cast<unsigned long long>(k.incomplete),
        static_cast<unsigned long long>(k.timeouts), static_cast<unsigned long long>(k.dropped),
        static_cast<unsigned long long>(k.late), static_cast<unsigned long long>(k.missing_packets),
        static_cast<unsigned long long>(s.camera->served_frames),
        static_cast<unsigned long long>(s.camera->served_blank),
        static_cast<unsigned long long>(k.triggers), s.camera->served_trigger_delay_mean_us,
        s.camera->served_trigger_delay_max_us, static_cast<unsigned long long>(k.stamp_rejected),
        static_cast<unsigned long long>(s.camera->frames_misassociated),
        static_cast<unsigned long long>(s.camera->frames_untagged));
  }
}

// Tracking is judged where the camera delivered as the loop is designed for: no burst of
// dropped frames (a loaded machine drops them in bursts, and several in a row on a bend cost
// millimetres: the look-ahead of the last frame is continued along its slope) and nearly every
// frame within its period (a frame two periods old shortens the look-ahead the feedforward
// needs). Elsewhere the run is judged by what does not depend on the machine's speed.
// The loop must also have kept its slots: an overrun skips slots, which the simulated robot
// bridges by its missing-setpoint reaction (continue, then brake), a transient of millimetres
// judged on its own by Realtime.AStalledLoopIsBridgedByTheRobotsReactionAndResumedWithinTheLimits.
bool delivered_as_a_camera_should(const RunSummary& s) {
  const std::uint64_t old = s.frame_age_steps[2] + s.frame_age_steps[3];
  if (s.max_frame_gap_cycles <= 2 && old * 10 <= s.frames && s.skipped_slots == 0) {
    return true;
  }
  std::printf(
      "tracking not judged: longest gap %llu cycles, %llu of %llu frames 2+ steps old, %llu "
      "skipped slots\n",
      static_cast<unsigned long long>(s.max_frame_gap_cycles), static_cast<unsigned long long>(old),
      static_cast<unsigned long long>(s.frames), static_cast<unsigned long long>(s.skipped_slots));
  return false;
}

TEST(AravisLoop, TracksTheLineOnFramesThatCrossedGigEVision) {
  const AppConfig direct =
      load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  const RunSummary peer = run(direct);
  // The probe counts the loop thread (named lt-loop while its executive runs) of this run.
  linetrack_alloc_probe_reset();
  const AppConfig gige = gige_config();
  const RunSummary s = run(gige);
  const LinetrackAllocCounts counts = linetrack_alloc_probe_counts();
  print("cell's own camera", peer);
  print("GigE Vision (fake camera on loopback)", s);
  std::printf("path error GigE / own camera: %.2f; loop thread: %llu allocator calls, %llu frees\n",
              s.mean_path_error_mm / peer.mean_path_error_mm,
              static_cast<unsigned long long>(allocations(counts)),
              static_cast<unsigned long long>(counts.free_calls));
  ASSERT_TRUE(s.camera.has_value());
  const CameraSummary& c = *s.camera;
  // The emulated camera sent frames, none damaged or untagged; the loop received frames, each
  // exposed in the slot of the trigger it was tied to (the served frames carry the tick their
  // exposure fell in: the truth); every trigger's frame is accounted for.
  EXPECT_GT(c.served_frames, 0U);
  expect_frames(s);
  EXPECT_LE(c.frames_untagged, c.served_blank);  // a blank frame (no exposure came) has no tag
  EXPECT_EQ(c.frames_misassociated, 0U);
  EXPECT_EQ(c.stats.incomplete, 0U);
  EXPECT_LE(c.stats.frames + c.stats.stamp_rejected, c.stats.triggers);
  EXPECT_LE(c.stats.max_stamp_error_ns, 2'000'000);  // camera.max_stamp_error_s of sim-paper
  EXPECT_EQ(s.sim.velocity_limit_violations + s.sim.acceleration_limit_violations, 0U);
  EXPECT_EQ(allocations(counts), 0U);
  EXPECT_EQ(counts.free_calls, 0U);
  if (s.vision_lost) {
    // Only frames the driver would not vouch for can have taken the line away.
    EXPECT_GT(c.stats.stamp_rejected + c.stats.timeouts + c.stats.dropped + c.stats.late, 0U);
  } else if (delivered_as_a_camera_should(s)) {
    // The line is followed: a broken association or stamp costs millimetres (a frame one period
    // off is 14 mm of path at 0.7 m/s); the cell's own camera gives ~0.02 mm. A frame exposed
    // d after its trigger shows the line up to speed x d away: the driver measured d (its
    // camera stamps against the triggers, within camera.max_stamp_error_s), and a loaded
    // machine delays the emulated camera's software triggers by a millisecond on average (seen
    // once in 24 runs: 1.1 mm).
    const double late_mm = gige.cycle.reference.speed_mps *
                           static_cast<double>(c.stats.sum_stamp_error_ns) /
                           static_cast<double>(std::max<std::uint64_t>(1, c.stats.frames)) * 1e-6;
    std::printf("mean stamp error of the frames used: %.3f mm of path\n", late_mm);
    EXPECT_GT(s.cycles_evaluated, 50U);
    EXPECT_LT(s.mean_path_error_mm, 0.5 + late_mm);
  }
}

TEST(AravisLoop, TheTruthSeesFramesTiedToTheWrongTrigger) {
  // A fault on purpose: the camera's stamp is taken to lie one period after its trigger, so the
  // driver ties every frame to the trigger before its own. The served frames' tags must show it.
  const RunSummary s = run(gige_config({"camera.stamp_delay_s=0.02"}));
  print("GigE Vision, stamp delay one period off (injected)", s);
  ASSERT_TRUE(s.camera.has_value());
  expect_frames(s);
  // Nearly all of them, however many: not a blank frame (no exposure came, no tag), nor one the
  // emulated camera stamped a whole period late (a stalled machine: its stamp then fits its
  // own trigger again; seen once in 24 runs, 146 of 147).
  EXPECT_GT(s.camera->frames_misassociated, 0U);
  EXPECT_GE(s.camera->frames_misassociated * 10, s.frames * 9);
}

TEST(AravisLoop, LostPacketsDamageFramesThatAreCountedAndSurvived) {
  // 0.03 % of the GVSP packets never sent: about one frame in ten (~300 packets each) damaged.
  const RunSummary s = run(gige_config({"sim.gige.lost_ratio=0.0003"}));
  print("GigE Vision, 0.03 % packets lost", s);
  ASSERT_TRUE(s.camera.has_value());
  const drivers::CameraStats& k = s.camera->stats;
  if (!kSanitized) {  // under a sanitizer the run may stop (vision lost) before a frame is hit
    EXPECT_GT(k.missing_packets, 0U);
    EXPECT_GT(k.incomplete + k.timeouts + k.dropped, 0U);  // detected, not handed on
  }
  EXPECT_LE(k.frames + k.incomplete + k.timeouts + k.dropped + k.stamp_rejected, k.triggers);
  EXPECT_LE(s.camera->frames_untagged, s.camera->served_blank);
  EXPECT_EQ(s.camera->frames_misassociated, 0U);
  expect_frames(s);
  EXPECT_EQ(s.sim.velocity_limit_violations + s.sim.acceleration_limit_violations, 0U);
  if (!s.vision_lost && delivered_as_a_camera_should(s)) {
    // Survived: the previous frame's look-ahead carried the missing steps.
    EXPECT_GT(s.cycles_evaluated, 50U);
    EXPECT_LT(s.mean_path_error_mm, 2.0);
  }
}

TEST(AravisLoop, TheCommandLineRunsTheCellOverGigEVisionAndReportsTheCamera) {
  const std::string cmd = std::string(LINETRACK_BINARY) + " run -c " + LINETRACK_SOURCE_DIR +
                          "/config/sim-paper.yaml --realtime --duration 1.5 --json --set "
                          "camera.driver=aravis --set sim.gige.serve=true 2>/dev/null";
  int status = -1;
  const std::string out = output_of(cmd, status);
  ASSERT_TRUE(WIFEXITED(status));
  // 1 is a controlled stop (vision lost): only where frames were dropped (a loaded machine).
  const int code = WEXITSTATUS(status);
  const nlohmann::json j = nlohmann::json::parse(out);
  const nlohmann::json& c = j["camera"];
  if (code != 0) {
    EXPECT_EQ(code, 1) << out;
    EXPECT_TRUE(j["vision_lost"].get<bool>()) << out;
    EXPECT_GT(c["stamp_rejected"].get<int>() + c["timeouts"].get<int>() + c["dropped"].get<int>() +
                  c["late"].get<int>(),
              0)
        << out;
  }
  EXPECT_EQ(c["driver"], "aravis");
  EXPECT_EQ(c["served"], "gige");
  EXPECT_GT(c["served_frames"].get<int>(), 0);
  if (!kSanitized) {
    EXPECT_GT(c["frames"].get<int>(), 0);
  }
  EXPECT_EQ(c["frames_misassociated"].get<int>(), 0);
}

TEST(AravisLoop, TriggerTestTakesTheServedFramesAndTiesEachToItsPulse) {
  const std::string cmd = std::string(LINETRACK_BINARY) + " trigger-test -c " +
                          LINETRACK_SOURCE_DIR +
                          "/config/sim-paper.yaml --count 60 --json --set camera.driver=aravis "
                          "--set sim.gige.serve=true 2>/dev/null";
  int status = -1;
  const std::string out = output_of(cmd, status);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_EQ(WEXITSTATUS(status), 0) << out.substr(0, 2000);
  const nlohmann::json j = nlohmann::json::parse(out);
  const nlohmann::json& c = j["camera"];
  std::printf(
      "trigger-test over GigE: %d frames, lost %zu, extra %d, %d association errors; "
      "trigger -> camera stamp p50 %.0f us, camera stamp -> arrival p50 %.0f us, "
      "arrival -> loop p50 %.0f us\n",
      c["frames"].get<int>(), c["lost_ticks"].size(), c["extra"].get<int>(),
      c["association_errors"].get<int>(), c["trigger_to_camera"]["p50_us"].get<double>(),
      c["camera_to_arrival"]["p50_us"].get<double>(), c["arrival_to_loop"]["p50_us"].get<double>());
  // Every pulse's frame is taken once, tied to the pulse whose tick it carries; the fake camera
  // needs its first few triggers to arm after the acquisition starts (measured: 2-5).
  EXPECT_GT(c["served_frames"].get<int>(), 0);
  EXPECT_EQ(c["frames"].get<std::size_t>() + c["lost_ticks"].size(),
            60U + c["extra"].get<std::size_t>());
  EXPECT_GT(c["frames"].get<int>(), 0);
  EXPECT_EQ(c["association_errors"].get<int>(), 0);
  // The three latencies are measured for every frame and add up to trigger -> taken.
  for (const auto& f : c["frame_list"]) {
    EXPECT_LE(f["trigger_ns"].get<std::int64_t>(), f["arrival_ns"].get<std::int64_t>());
    EXPECT_LE(f["arrival_ns"].get<std::int64_t>(), f["taken_ns"].get<std::int64_t>());
  }
}

// A real camera (here Aravis' own fake camera program, not the simulated cell) with no robot:
// trigger-test needs none, so robot.interface: sim is no reason to refuse. The camera's frames
// carry no tags: there is no truth, and none is claimed.
TEST(AravisLoop, TriggerTestTakesARealCameraWithoutARobot) {
  const pid_t camera = fork();
  ASSERT_GE(camera, 0);
  if (camera == 0) {
    execlp("arv-fake-gv-camera-0.8", "arv-fake-gv-camera-0.8", "-i", "127.0.0.1", "-s", "LT-REAL",
           static_cast<char*>(nullptr));
    _exit(127);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the camera's sockets up
  const std::string cmd = std::string(LINETRACK_BINARY) + " trigger-test -c " +
                          LINETRACK_SOURCE_DIR +
                          "/config/sim-paper.yaml --count 30 --json --set camera.driver=aravis "
                          "--set camera.width_px=512 "
                          "--set camera.height_px=512 --set camera.principal_point_px=[256,256] "
                          "2>&1";
  int status = -1;
  const std::string out = output_of(cmd, status);
  kill(camera, SIGTERM);
  waitpid(camera, nullptr, 0);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_EQ(WEXITSTATUS(status), 0) << out.substr(0, 2000);
  const nlohmann::json j = nlohmann::json::parse(out.substr(out.find('{')));
  const nlohmann::json& c = j["camera"];
  std::printf("trigger-test, real camera without a robot: %d frames, %zu lost, %d not tied\n",
              c["frames"].get<int>(), c["lost_ticks"].size(), c["stamp_rejected"].get<int>());
  // That program polls for a software trigger at its own pace (Aravis' default, far slower than
  // the period): most of its frames are exposed too long after their trigger and are not tied,
  // and say so.
  EXPECT_GT(c["complete"].get<int>() + c["stamp_rejected"].get<int>(), 0);
  EXPECT_EQ(c["frames"].get<std::size_t>() + c["lost_ticks"].size(),
            30U + c["extra"].get<std::size_t>());
  EXPECT_EQ(c["served_frames"].get<int>(), 0);
}

}  // namespace
}  // namespace linetrack::firmware

int main(int argc, char** argv) {
  // Refuse to run where discovery could reach a real network: loopback must be the only
  // interface (a private network namespace, `unshare -n` + `ip link set lo up`).
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) {
    std::perror("getifaddrs");
    return 1;
  }
  for (ifaddrs* i = list; i != nullptr; i = i->ifa_next) {
    if (std::strcmp(i->ifa_name, "lo") != 0) {
      std::fprintf(stderr, "aravis loop tests: interface %s present: run inside `unshare -n`\n",
                   i->ifa_name);
      freeifaddrs(list);
      return 1;
    }
  }
  freeifaddrs(list);
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
