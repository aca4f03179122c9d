// `linetrack run` closed on frames that crossed real GVCP/GVSP: the simulated cell served as
// Aravis' fake GigE Vision camera on 127.0.0.1, read by the Aravis driver, on the wall clock.
// Runs only in a private network namespace with loopback alone (ctest starts it under
// `unshare -n`); main() refuses otherwise. Heap allocations in the loop thread are counted by a
// replaced operator new: the camera's side of the loop must not allocate either.
#include <gtest/gtest.h>
#include <ifaddrs.h>
#include <sys/wait.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <nlohmann/json.hpp>
#include <string>

#include "linetrack/firmware/sim_session.hpp"

namespace {
std::atomic<std::size_t> g_loop_allocations{0};
thread_local bool t_loop_thread = false;

void* counted_alloc(std::size_t n) {
  if (t_loop_thread) {
    g_loop_allocations.fetch_add(1, std::memory_order_relaxed);
  }
  if (void* p = std::malloc(n == 0 ? 1 : n)) {
    return p;
  }
  throw std::bad_alloc();
}
void hook(bool begin) {
  if (begin) {
    t_loop_thread = true;
  }
}
}  // namespace

void* operator new(std::size_t n) { return counted_alloc(n); }
void* operator new[](std::size_t n) { return counted_alloc(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace linetrack::firmware {
namespace {

// Under AddressSanitizer the emulated camera (rendering, Aravis' threads) runs several times
// slower in the same process: its exposures and the host's arrival stamps slip past their slots,
// which is the world being slow, not the driver. The sanitizer build checks what does not depend
// on speed (memory safety, counters, tags, no allocation); the release build, run alone, the rest.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
constexpr bool kTimingHolds = false;
#else
constexpr bool kTimingHolds = true;
#endif

AppConfig gige_config(const std::vector<std::string>& extra = {}) {
  std::vector<std::string> sets = {"camera.driver=aravis", "sim.gige.serve=true"};
  sets.insert(sets.end(), extra.begin(), extra.end());
  return load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", sets);
}

RunSummary run(const AppConfig& c, void (*cycle_hook)(bool) = nullptr) {
  SimSession session(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false);
  RealtimeOptions ro;
  ro.executive = c.executive;
  ro.cycle_hook = cycle_hook;
  return session.run_realtime(RunOptions{}, ro, nullptr);
}

void print(const char* name, const RunSummary& s) {
  std::printf(
      "%s: %llu cycles, %llu frames (age 1/2/3+: %llu/%llu/%llu), mean path error %.4f mm, "
      "max %.3f mm\n",
      name, static_cast<unsigned long long>(s.cycles), static_cast<unsigned long long>(s.frames),
      static_cast<unsigned long long>(s.frame_age_steps[1]),
      static_cast<unsigned long long>(s.frame_age_steps[2]),
      static_cast<unsigned long long>(s.frame_age_steps[3]), s.mean_path_error_mm,
      s.max_path_error_mm);
  if (s.camera) {
    const drivers::CameraStats& k = s.camera->stats;
    std::printf(
        "  camera: %llu complete, %llu incomplete, %llu timed out, %llu dropped, %llu late, "
        "%llu missing packets; served %llu (%llu blank) of %llu triggers; trigger->exposure "
        "%.0f us mean, %.0f us max; %llu misassociated, %llu untagged\n",
        static_cast<unsigned long long>(k.frames), static_cast<unsigned long long>(k.incomplete),
        static_cast<unsigned long long>(k.timeouts), static_cast<unsigned long long>(k.dropped),
        static_cast<unsigned long long>(k.late), static_cast<unsigned long long>(k.missing_packets),
        static_cast<unsigned long long>(s.camera->served_frames),
        static_cast<unsigned long long>(s.camera->served_blank),
        static_cast<unsigned long long>(k.triggers), s.camera->served_trigger_delay_mean_us,
        s.camera->served_trigger_delay_max_us,
        static_cast<unsigned long long>(s.camera->frames_misassociated),
        static_cast<unsigned long long>(s.camera->frames_untagged));
  }
}

TEST(AravisLoop, TracksTheLineOnFramesThatCrossedGigEVision) {
  std::thread([] {
    t_loop_thread = true;
    ::operator delete(::operator new(16));  // the counter must see the loop thread's allocations
  }).join();
  ASSERT_EQ(g_loop_allocations.load(), 1U);
  g_loop_allocations = 0;
  const AppConfig direct =
      load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  const RunSummary peer = run(direct);
  const RunSummary s = run(gige_config(), hook);
  print("cell's own camera", peer);
  print("GigE Vision (fake camera on loopback)", s);
  std::printf("path error GigE / own camera: %.2f; %zu allocations in the loop thread\n",
              s.mean_path_error_mm / peer.mean_path_error_mm, g_loop_allocations.load());
  ASSERT_TRUE(s.camera.has_value());
  const CameraSummary& c = *s.camera;
  // Speed-independent: the emulated camera sent frames, none damaged, none untagged, no more
  // frames than triggers, no limit broken, nothing allocated in the loop thread.
  EXPECT_GT(c.served_frames, 0U);
  EXPECT_EQ(c.frames_untagged, 0U);
  EXPECT_EQ(c.stats.incomplete, 0U);
  EXPECT_LE(c.stats.frames + c.stats.trigger_resyncs, c.stats.triggers);
  EXPECT_EQ(s.sim.velocity_limit_violations + s.sim.acceleration_limit_violations, 0U);
  EXPECT_EQ(g_loop_allocations.load(), 0U);
  if (kTimingHolds) {
    // Nearly every cycle took a new frame, each associated with the step of its own trigger
    // (the served frames carry the tick they were triggered in). A trigger that reaches the
    // emulated camera more than a period late (a loaded machine) is exposed in the next slot:
    // the camera really took it then, so the evaluation counts it; a broken association fails
    // every frame.
    EXPECT_FALSE(s.vision_lost);
    EXPECT_GT(s.cycles_evaluated, 50U);
    EXPECT_GE(s.frames, s.cycles * 9 / 10);
    EXPECT_LE(c.frames_misassociated, s.frames / 50);
    EXPECT_EQ(c.served_blank, 0U);
    // The line is followed: a broken association or stamp costs millimetres (a frame one period
    // off is 14 mm of path at 0.7 m/s); the cell's own camera gives ~0.02 mm.
    EXPECT_LT(s.mean_path_error_mm, 0.5);
  }
}

TEST(AravisLoop, LostPacketsDamageFramesThatAreCountedAndSurvived) {
  // 0.03 % of the GVSP packets never sent: about one frame in ten (~300 packets each) damaged.
  const RunSummary s = run(gige_config({"sim.gige.lost_ratio=0.0003"}));
  print("GigE Vision, 0.03 % packets lost", s);
  ASSERT_TRUE(s.camera.has_value());
  const drivers::CameraStats& k = s.camera->stats;
  EXPECT_GT(k.missing_packets, 0U);
  EXPECT_GT(k.incomplete + k.timeouts + k.dropped, 0U);  // detected, not handed on
  EXPECT_LE(k.frames + k.incomplete + k.timeouts + k.dropped, k.triggers);
  EXPECT_EQ(s.camera->frames_untagged, 0U);
  EXPECT_EQ(s.sim.velocity_limit_violations + s.sim.acceleration_limit_violations, 0U);
  if (kTimingHolds) {
    EXPECT_LE(s.camera->frames_misassociated, s.frames / 50);
    // Survived: the previous frame's look-ahead carried the missing steps.
    EXPECT_FALSE(s.vision_lost);
    EXPECT_GT(s.cycles_evaluated, 50U);
    EXPECT_LT(s.mean_path_error_mm, 2.0);
  }
}

TEST(AravisLoop, TheCommandLineRunsTheCellOverGigEVisionAndReportsTheCamera) {
  const std::string cmd = std::string(LINETRACK_BINARY) + " run -c " + LINETRACK_SOURCE_DIR +
                          "/config/sim-paper.yaml --realtime --duration 1.5 --json --set "
                          "camera.driver=aravis --set sim.gige.serve=true 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p) != nullptr) {
    out += buf;
  }
  const int status = pclose(p);
  ASSERT_TRUE(WIFEXITED(status));
  // 1 is a controlled stop (vision lost): where the emulated camera is too slow for its slots.
  const int code = WEXITSTATUS(status);
  if (kTimingHolds) {
    EXPECT_EQ(code, 0) << out;
  } else {
    EXPECT_TRUE(code == 0 || code == 1) << out;
  }
  const nlohmann::json j = nlohmann::json::parse(out);
  EXPECT_EQ(j["camera"]["driver"], "aravis");
  EXPECT_EQ(j["camera"]["served"], "gige");
  EXPECT_GT(j["camera"]["served_frames"].get<int>(), 0);
  if (kTimingHolds) {
    EXPECT_GT(j["camera"]["frames"].get<int>(), 50);
    EXPECT_LE(j["camera"]["frames_misassociated"].get<int>(), j["frames"].get<int>() / 50);
  }
}

TEST(AravisLoop, TriggerTestTakesTheServedFramesAndTiesEachToItsPulse) {
  const std::string cmd = std::string(LINETRACK_BINARY) + " trigger-test -c " +
                          LINETRACK_SOURCE_DIR +
                          "/config/sim-paper.yaml --count 60 --json --set camera.driver=aravis "
                          "--set sim.gige.serve=true 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[65536];
  while (std::fgets(buf, sizeof buf, p) != nullptr) {
    out += buf;
  }
  const int status = pclose(p);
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
  if (kTimingHolds) {
    EXPECT_GE(c["frames"].get<int>(), 52);
    EXPECT_LE(c["lost_ticks"].size(), 8U);
    for (const auto& t : c["lost_ticks"]) {
      EXPECT_LT(t.get<int>(), 8) << "a frame lost after the start";
    }
    EXPECT_LE(c["association_errors"].get<int>(), 1);
    EXPECT_LE(c["extra"].get<int>(), 1);
  }
  // The three latencies are measured for every frame and add up to trigger -> taken.
  for (const auto& f : c["frame_list"]) {
    EXPECT_LE(f["trigger_ns"].get<std::int64_t>(), f["arrival_ns"].get<std::int64_t>());
    EXPECT_LE(f["arrival_ns"].get<std::int64_t>(), f["taken_ns"].get<std::int64_t>());
  }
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
