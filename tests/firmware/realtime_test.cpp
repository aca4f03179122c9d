// `run --realtime`: the loop thread under the RT executive on the wall clock. Heap allocations
// in the loop thread are counted by a replaced operator new; SIGTERM gives a controlled stop.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <pthread.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <new>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "alloc_probe.hpp"
#include "faulting_robot.hpp"
#include "linetrack/firmware/sim_session.hpp"

namespace {
std::atomic<std::size_t> g_loop_cycles{0};

// Counts the cycles; the probe counts the loop thread's allocator calls by its name (lt-loop,
// from the end of its set-up until the executive returns).
void hook(bool begin) {
  if (begin) {
    g_loop_cycles.fetch_add(1, std::memory_order_relaxed);
  }
}
// Stalls the loop thread once, for 150 ms (7.5 periods of 20 ms) before the cycle 60 of a run
// (1.2 s in: mid-path, at full speed).
std::atomic<int> g_stall_cycle{0};
void stall_hook(bool begin) {
  if (begin && g_stall_cycle.fetch_add(1) == 60) {
    std::this_thread::sleep_for(std::chrono::milliseconds(150));
  }
}
// The end-of-run tests: from cycle 60 of a run (1.2 s in, the arm at full speed) the hook
// either sets the stop flag (as SIGTERM would) or stalls three cycles in a row for 30 ms each
// (1.5 periods: three overruns in a row).
std::atomic<int> g_end_cycle{0};
std::atomic<bool> g_end_stop{false};
void signal_hook(bool begin) {
  if (begin && g_end_cycle.fetch_add(1) == 60) {
    g_end_stop.store(true);
  }
}
void overrun_hook(bool begin) {
  if (begin) {
    const int n = g_end_cycle.fetch_add(1);
    if (n >= 60 && n < 63) {
      std::this_thread::sleep_for(std::chrono::milliseconds(30));
    }
  }
}
// Wakes the loop late twice without an overrun (14 ms of the 20 ms period before the cycle's
// joint read), once while tracking and once while braking after a fault at cycle 60: a late
// cycle, not a skipped slot, which a fake robot must not mistake for one.
void late_wake_hook(bool begin) {
  if (begin) {
    const int n = g_end_cycle.fetch_add(1);
    if (n == 30 || n == 66) {
      std::this_thread::sleep_for(std::chrono::milliseconds(14));
    }
  }
}
}  // namespace

namespace linetrack::firmware {
namespace {

using ::testing::HasSubstr;

TEST(Realtime, NoHeapAllocationInTheLoopThreadOver10000Cycles) {
  // The probe must see allocations of a thread named as the loop, or zero proves nothing.
  linetrack_alloc_probe_reset();
  std::thread([] {
    (void)pthread_setname_np(pthread_self(), "lt-loop");
    ::operator delete(::operator new(16));  // explicit: a new-expression may be elided
    (void)pthread_setname_np(pthread_self(), "lt-loop-done");
  }).join();
  ASSERT_EQ(allocations(linetrack_alloc_probe_counts()), 1U);
  // Set-up (the identification, the session) allocates freely on threads not named lt-loop.
  // A 1 ms loop so that 10^4 cycles take seconds, with a feedforward identified for it.
  const std::string src = LINETRACK_SOURCE_DIR;
  const auto dir =
      std::filesystem::temp_directory_path() / ("linetrack-rt-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string ff = (dir / "ff.yaml").string();
  std::vector<std::string> sets = {"loop.period_s=0.001", "control.feedforward_file=" + ff,
                                   "sim.robot.substeps=2", "camera.exposure_s=0.0005"};
  AppConfig c = load_app_config(src + "/config/sim-paper.yaml", sets);
  save_feedforward(ff, identify(c).model, "test");
  SimSession session(c, control::CalibrationParams{}, /*online=*/true, /*lockstep=*/false);
  RealtimeOptions ro;
  ro.executive = c.executive;
  ro.cycle_hook = hook;
  std::uint64_t cycles = 0;
  std::uint64_t overruns = 0;
  linetrack_alloc_probe_reset();
  while (g_loop_cycles.load() < 10000) {
    RunOptions o;
    o.adapt_online = true;
    const RunSummary s = session.run_realtime(o, ro, nullptr);
    EXPECT_TRUE(s.realtime);
    cycles += s.cycles;
    overruns += s.overruns;
  }
  const LinetrackAllocCounts counts = linetrack_alloc_probe_counts();
  std::printf("%zu loop cycles, %llu overruns, loop thread: %llu allocator calls, %llu frees\n",
              g_loop_cycles.load(), static_cast<unsigned long long>(overruns),
              static_cast<unsigned long long>(allocations(counts)),
              static_cast<unsigned long long>(counts.free_calls));
  EXPECT_GE(cycles, 10000U);
  EXPECT_EQ(allocations(counts), 0U);
  EXPECT_EQ(counts.free_calls, 0U);
  std::filesystem::remove_all(dir);
}

TEST(Realtime, AStalledLoopIsBridgedByTheRobotsReactionAndResumedWithinTheLimits) {
  // An overrun skips slots. The simulated joint controller does what a real one must (never
  // hold a moving target): it continues the last setpoint for 2 cycles, then brakes to rest
  // path-synchronously, and reports where that took it. The loop continues from there, and its
  // plan pauses only by the slots the robot did not advance along its path.
  const std::string src = LINETRACK_SOURCE_DIR;
  // On a plain surface (no cover, glints or crossings): the stall's own cost is judged.
  const AppConfig c = load_app_config(
      src + "/config/sim-paper.yaml",
      {"sim.camera.background_texture=0", "sim.line.texture=0", "sim.line.width_variation=0",
       "sim.line.glints_per_m=0", "sim.line.gaps_m=[]", "sim.line.crossings=[]"});
  RunOptions o;  // the whole path
  RealtimeOptions ro;
  ro.executive = c.executive;
  SimSession calm(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false);
  const RunSummary base = calm.run_realtime(o, ro, nullptr);
  SimSession stalled(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false);
  ro.cycle_hook = stall_hook;
  g_stall_cycle = 0;
  const RunSummary s = stalled.run_realtime(o, ro, nullptr);
  std::printf(
      "calm: %.4f mm (%llu skipped slots); stalled: %.4f mm, max %.3f mm, %llu skipped, the "
      "robot's reaction %llu continued + %llu braking cycles\n",
      base.mean_path_error_mm, static_cast<unsigned long long>(base.skipped_slots),
      s.mean_path_error_mm, s.max_path_error_mm, static_cast<unsigned long long>(s.skipped_slots),
      static_cast<unsigned long long>(s.sim.extrapolated_setpoints),
      static_cast<unsigned long long>(s.sim.braked_setpoints));
  ASSERT_GE(s.skipped_slots, 6U);  // the stall happened
  // Two continued setpoints for the stall; a loaded machine may add overruns of its own, each
  // bridged the same way (at most two continued setpoints each).
  EXPECT_GE(s.sim.extrapolated_setpoints, 2U);
  EXPECT_LE(s.sim.extrapolated_setpoints, 2U * s.overruns);
  EXPECT_GE(s.sim.braked_setpoints, 1U);
  EXPECT_GT(s.cycles_evaluated, 50U);
  // Every setpoint of the loop, judged from where the reaction took the joints: within every
  // limit (a hold, as before, was a stop within one period from full speed).
  EXPECT_EQ(s.sim.velocity_limit_violations, 0U);
  EXPECT_EQ(s.sim.acceleration_limit_violations, 0U);
  EXPECT_EQ(s.sim.position_limit_violations, 0U);
  // One lost 150 ms costs a transient, not the run (measured 0.38 mm mean, 3.8 mm max: the arm
  // brakes and speeds up again within the limits; jumping ahead by the missed steps gave 0.66 /
  // 6.2 mm).
  // Judged where the stall was the only overrun (the machine's own add transients of theirs).
  if (s.overruns == 1) {
    EXPECT_EQ(s.sim.extrapolated_setpoints, 2U);
    EXPECT_LT(s.max_path_error_mm, 6.0);
    EXPECT_LT(s.mean_path_error_mm, 0.6);
  } else {
    std::printf("%llu overruns besides the stall: its error not judged\n",
                static_cast<unsigned long long>(s.overruns - 1));
  }
  // The whole path: both runs complete, at rest.
  for (const RunSummary* r : {&base, &s}) {
    EXPECT_EQ(r->end, RunEnd::kCompleted);
    EXPECT_TRUE(r->end_at_rest);
    EXPECT_LT(r->last_command_speed_rad_s, 1e-3);
  }
  std::printf("completed (wall clock): last commanded speed %.3g rad/s\n",
              base.last_command_speed_rad_s);
}

std::uint64_t limit_violations(const RunSummary& s) {
  return s.sim.position_limit_violations + s.sim.velocity_limit_violations +
         s.sim.acceleration_limit_violations;
}

void print_end(const char* what, const RunSummary& s) {
  std::printf("%s: end.reason %s at tick %lld, %llu stop cycles, last commanded speed %.3g rad/s\n",
              what, to_string(s.end), static_cast<long long>(s.end_tick),
              static_cast<unsigned long long>(s.stop_cycles), s.last_command_speed_rad_s);
}

TEST(RealtimeEnd, TheStopFlagIsAControlledStop) {
  const AppConfig c =
      load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  SimSession session(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false);
  RealtimeOptions ro;
  ro.executive = c.executive;
  ro.cycle_hook = signal_hook;
  g_end_cycle = 0;
  g_end_stop = false;
  const RunSummary s = session.run_realtime({}, ro, &g_end_stop);
  print_end("stop flag", s);
  EXPECT_EQ(s.end, RunEnd::kSignal);
  EXPECT_TRUE(s.stopped_by_signal);
  EXPECT_FALSE(s.fault);
  EXPECT_GE(s.end_tick, 61);
  EXPECT_GT(s.stop_cycles, 5U);  // it was moving: braking took cycles
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  EXPECT_EQ(limit_violations(s), 0U);
}

TEST(RealtimeEnd, AnOverrunFaultBrakesTheArmBeforeTheLoopEnds) {
  // loop.overrun_policy: fault after 3 overruns in a row. The executive used to return at the
  // third: the robot kept the setpoint of a cycle at full speed. Now the body gets stop cycles.
  const AppConfig c =
      load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml",
                      {"loop.overrun_policy=fault", "loop.max_consecutive_overruns=3"});
  SimSession session(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false);
  RealtimeOptions ro;
  ro.executive = c.executive;
  ro.cycle_hook = overrun_hook;
  g_end_cycle = 0;
  const RunSummary s = session.run_realtime({}, ro, nullptr);
  print_end("overrun fault", s);
  EXPECT_EQ(s.end, RunEnd::kOverrunFault);
  EXPECT_STREQ(to_string(s.end), "overrun_fault");
  EXPECT_TRUE(s.fault);
  EXPECT_GE(s.overruns, 3U);
  EXPECT_GE(s.end_tick, 60);
  // The body got its stop cycles (the executive used to return at the fault: none); the stalls
  // held the robot already (after skipped slots the limiter restarts from rest), so braking
  // is short here.
  EXPECT_GE(s.stop_cycles, 5U);
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  // As in the stalled-loop test: the simulated arm holds its setpoint through a skipped slot
  // (a stop within one period, which its acceleration check counts); the loop's own setpoints
  // keep the limits.
  EXPECT_EQ(s.sim.velocity_limit_violations, 0U);
  EXPECT_EQ(s.sim.position_limit_violations, 0U);
  EXPECT_LE(s.sim.acceleration_limit_violations, s.skipped_slots);
}

TEST(RealtimeEnd, LosingTheLineIsAControlledStop) {
  const AppConfig c = load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml",
                                      {"sim.drop_frames_from_s=1.0", "sim.drop_frames=1000"});
  SimSession session(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false);
  RealtimeOptions ro;
  ro.executive = c.executive;
  const RunSummary s = session.run_realtime({}, ro, nullptr);
  print_end("vision lost", s);
  EXPECT_EQ(s.end, RunEnd::kVisionLost);
  EXPECT_TRUE(s.vision_lost);
  EXPECT_GT(s.stop_cycles, 5U);
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  EXPECT_EQ(limit_violations(s), 0U);
}

TEST(RealtimeEnd, ARobotFaultBrakesTheCommandWhileTheDrivesQuickStop) {
  const AppConfig c =
      load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  test::FaultingRobot robot(start_joints(c), c.cycle.limits, c.cycle.period, 60, true);
  SimSession session(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false, &robot);
  RealtimeOptions ro;
  ro.executive = c.executive;
  ro.cycle_hook = late_wake_hook;
  g_end_cycle = 0;
  const RunSummary s = session.run_realtime({}, ro, nullptr);
  print_end("robot fault", s);
  std::printf(
      "robot fault: %.3g rad/s at the fault, %lld setpoints after it, velocity %.2f, "
      "acceleration %.2f of the limits (%.2f if a long gap was a skipped slot; %llu skipped)\n",
      robot.speed_at_fault, static_cast<long long>(robot.setpoints_after_fault),
      robot.max_velocity_ratio, robot.max_acceleration_ratio,
      robot.max_acceleration_ratio_if_skipped, static_cast<unsigned long long>(s.skipped_slots));
  EXPECT_EQ(s.end, RunEnd::kRobotFault);
  EXPECT_TRUE(s.fault);
  EXPECT_GT(robot.speed_at_fault, 0.1);
  // The drives' ramp (50 slots) was waited out: a slot an overrun skipped carries no setpoint.
  EXPECT_GE(robot.setpoints_after_fault + static_cast<std::int64_t>(s.skipped_slots), 50);
  EXPECT_LT(robot.last_speed_after_fault, 1e-3);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LE(robot.max_velocity_ratio, 1.0);
  // Strictly unless the host made the loop skip a slot (the late wakes alone do not).
  EXPECT_LE(
      s.skipped_slots == 0 ? robot.max_acceleration_ratio : robot.max_acceleration_ratio_if_skipped,
      1.0);
}

TEST(RealtimeEnd, ACameraDriverFaultIsAControlledStop) {
  const AppConfig c = load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml",
                                      {"sim.camera_fault_from_s=1.2"});
  SimSession session(c, control::CalibrationParams{}, /*online=*/false, /*lockstep=*/false);
  RealtimeOptions ro;
  ro.executive = c.executive;
  const RunSummary s = session.run_realtime({}, ro, nullptr);
  print_end("camera driver fault", s);
  EXPECT_EQ(s.end, RunEnd::kDriverFault);
  EXPECT_TRUE(s.fault);
  EXPECT_GT(s.stop_cycles, 5U);
  EXPECT_TRUE(s.end_at_rest);
  EXPECT_LT(s.last_command_speed_rad_s, 1e-3);
  EXPECT_EQ(limit_violations(s), 0U);
}

struct Child {
  int status = 0;
  std::string out;
  std::string err;
};

/// Runs linetrack with @p args; sends SIGTERM after @p term_after (0: never).
// Whether process @p pid has a handler for SIGTERM (bit 15 of SigCgt in /proc/PID/status).
bool catches_sigterm(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("SigCgt:", 0) == 0) {
      return ((std::stoull(line.substr(7), nullptr, 16) >> (SIGTERM - 1)) & 1U) != 0;
    }
  }
  return false;
}

Child run_linetrack(const std::vector<std::string>& args, std::chrono::milliseconds term_after) {
  const auto dir = std::filesystem::temp_directory_path();
  const std::string out = (dir / ("lt-out-" + std::to_string(::getpid()))).string();
  const std::string err = (dir / ("lt-err-" + std::to_string(::getpid()))).string();
  const pid_t pid = ::fork();
  if (pid == 0) {
    if (std::freopen(out.c_str(), "w", stdout) == nullptr ||
        std::freopen(err.c_str(), "w", stderr) == nullptr) {
      std::_Exit(126);
    }
    std::vector<char*> argv;
    std::string bin = LINETRACK_BINARY;
    argv.push_back(bin.data());
    std::vector<std::string> copy = args;
    for (std::string& a : copy) {
      argv.push_back(a.data());
    }
    argv.push_back(nullptr);
    ::execv(bin.c_str(), argv.data());
    std::_Exit(127);
  }
  Child c;
  if (term_after.count() > 0) {
    // Not a fixed time after the start (under ASan and load the set-up took longer than one):
    // once the child catches SIGTERM (its handler is installed: SigCgt in /proc), then
    // term_after more, so that the signal comes in the middle of the motion.
    for (int i = 0; i < 6000 && !catches_sigterm(pid); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    std::this_thread::sleep_for(term_after);
    ::kill(pid, SIGTERM);
  }
  // Never hang the test suite: a child that does not end in 60 s is killed (and fails below).
  for (int i = 0; i < 600; ++i) {
    if (::waitpid(pid, &c.status, WNOHANG) == pid) {
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (i == 599) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &c.status, 0);
    }
  }
  std::stringstream so;
  so << std::ifstream(out).rdbuf();
  std::stringstream se;
  se << std::ifstream(err).rdbuf();
  c.out = so.str();
  c.err = se.str();
  std::filesystem::remove(out);
  std::filesystem::remove(err);
  return c;
}

TEST(Realtime, SigtermBringsTheRobotToAControlledStop) {
  const std::string cfg = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  // 30 s of path would be far longer than the test: the signal ends it after one second, in
  // the middle of the motion.
  const Child c = run_linetrack({"run", "-c", cfg, "--realtime", "--json", "--duration", "30",
                                 "--set", "cell.reference.end_m=1.3"},
                                std::chrono::milliseconds(1500));
  ASSERT_TRUE(WIFEXITED(c.status)) << c.err;
  EXPECT_EQ(WEXITSTATUS(c.status), 0) << c.err;
  const auto j = nlohmann::json::parse(c.out);
  EXPECT_TRUE(j["stopped_by_signal"].get<bool>());
  EXPECT_LT(j["cycles"].get<int>(), 1500);  // it did not run the 30 s
  EXPECT_EQ(j["robot"]["velocity_limit_violations"].get<int>(), 0);
  EXPECT_EQ(j["robot"]["acceleration_limit_violations"].get<int>(), 0);
  EXPECT_EQ(j["robot"]["position_limit_violations"].get<int>(), 0);
  EXPECT_THAT(c.err, HasSubstr("controlled stop"));
  EXPECT_THAT(c.err, HasSubstr("robot at rest"));
  EXPECT_EQ(j["end"]["reason"], "signal");
  EXPECT_TRUE(j["end"]["at_rest"].get<bool>());
  EXPECT_LT(j["end"]["last_command_speed_rad_s"].get<double>(), 1e-3);
  std::printf("SIGTERM: last commanded speed %.3g rad/s after %d stop cycles\n",
              j["end"]["last_command_speed_rad_s"].get<double>(),
              j["end"]["stop_cycles"].get<int>());
}

TEST(Realtime, ADurationEndIsAControlledStop) {
  // The case of issue 13: `run --realtime --duration 1.2` ended with commanded joint speeds up
  // to 0.7 rad/s in the last cycle; now the loop brakes to rest before it ends.
  const std::string cfg = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  const Child c = run_linetrack({"run", "--realtime", "--duration", "1.2", "-c", cfg, "--json"},
                                std::chrono::milliseconds(0));
  ASSERT_TRUE(WIFEXITED(c.status)) << c.err;
  EXPECT_EQ(WEXITSTATUS(c.status), 0) << c.err;
  const auto j = nlohmann::json::parse(c.out);
  std::printf("--duration 1.2: last commanded speed %.3g rad/s after %d stop cycles\n",
              j["end"]["last_command_speed_rad_s"].get<double>(),
              j["end"]["stop_cycles"].get<int>());
  EXPECT_EQ(j["end"]["reason"], "duration");
  // 1.2 s of 20 ms slots end at tick 59; slots skipped by an overrun (a loaded machine) move
  // the end's tick by as many.
  EXPECT_GE(j["end"]["tick"].get<int>(), 59);
  EXPECT_LE(j["end"]["tick"].get<int>() - 59, j["timing"]["skipped_slots"].get<int>());
  EXPECT_GT(j["end"]["stop_cycles"].get<int>(), 5);
  EXPECT_TRUE(j["end"]["at_rest"].get<bool>());
  EXPECT_LT(j["end"]["last_command_speed_rad_s"].get<double>(), 1e-3);
  EXPECT_FALSE(j["fault"].get<bool>());
  EXPECT_EQ(j["robot"]["velocity_limit_violations"].get<int>(), 0);
  EXPECT_EQ(j["robot"]["acceleration_limit_violations"].get<int>(), 0);
  EXPECT_EQ(j["robot"]["position_limit_violations"].get<int>(), 0);
}

TEST(Realtime, RequireRtFailsWithExitCode3WithoutRealtimeScheduling) {
  const std::string cfg = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  // Priority 0 asks for SCHED_OTHER: the loop then has no real-time scheduling, as without
  // privileges.
  const Child strict =
      run_linetrack({"run", "-c", cfg, "--realtime", "--require-rt", "--set", "loop.priority=0"},
                    std::chrono::milliseconds(0));
  ASSERT_TRUE(WIFEXITED(strict.status));
  EXPECT_EQ(WEXITSTATUS(strict.status), 3);
  EXPECT_THAT(strict.err, HasSubstr("--require-rt"));
  EXPECT_EQ(strict.out, "");  // nothing ran
  const Child lenient = run_linetrack(
      {"run", "-c", cfg, "--realtime", "--duration", "0.5", "--set", "loop.priority=0"},
      std::chrono::milliseconds(0));
  ASSERT_TRUE(WIFEXITED(lenient.status));
  EXPECT_EQ(WEXITSTATUS(lenient.status), 0);
  EXPECT_THAT(lenient.err, HasSubstr("warning: the loop runs without real-time guarantees"));
}

}  // namespace
}  // namespace linetrack::firmware
