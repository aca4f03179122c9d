// The adaptation thread beside the loop: the loop never waits for it, a full ring drops and
// counts, and a stopped or stalled adaptation leaves the loop running on the last parameters.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>

#include "linetrack/firmware/sim_session.hpp"

namespace linetrack::firmware {
namespace {

AppConfig config(const std::string& name) {
  return load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/" + name + ".yaml",
                         {"sim.truth.optical_axis_rotation_rad=0.015"});
}

TEST(AdaptationThread, LoopRunsOnWhileTheAdaptationIsStalled) {
  // sim-fast: a pass has more cycles than the ring holds.
  const AppConfig c = config("sim-fast");
  SimSession session(c, control::CalibrationParams{}, true, /*lockstep=*/false);
  std::mutex m;
  std::condition_variable cv;
  bool release = false;
  std::atomic<int> stalled{0};
  session.thread()->set_hook([&](const rt::CycleRecord&) {
    std::unique_lock<std::mutex> lock(m);
    if (!release) {
      stalled = 1;
      // Stalled until the loop has finished (or 60 s pass, so a broken loop fails, not hangs).
      cv.wait_for(lock, std::chrono::seconds(60), [&] { return release; });
    }
  });
  const RunSummary s = session.run_pass({});
  // The whole pass ran while the adaptation thread was stuck on its first record (on a loaded
  // machine the thread may reach that record only after the pass: waited for, with patience).
  for (int i = 0; i < 6000 && stalled.load() == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(stalled.load(), 1);
  EXPECT_EQ(session.thread()->consumed(), 0U);
  EXPECT_GT(s.cycles, adapt::AdaptationThread::kRingCapacity);
  EXPECT_GT(s.records_dropped, 0U) << "a full ring must drop, not block";
  EXPECT_EQ(s.params_published, 0U);
  EXPECT_EQ(s.sim.velocity_limit_violations + s.sim.acceleration_limit_violations, 0U);
  EXPECT_GT(s.mean_path_error_mm, 0.5) << "no adaptation happened, so the rotation error shows";
  {
    std::lock_guard<std::mutex> lock(m);
    release = true;
  }
  cv.notify_all();
  // After the stall it catches up with what the ring held and adapts on the next passes (the
  // loop does not wait for it: a thread the machine starves drops records, so it may take
  // more than one pass; at most five).
  for (int pass = 0; pass < 5 && session.params().optical_axis_rotation_rad <= 0.005; ++pass) {
    (void)session.run_pass({});
  }
  session.thread()->stop();
  EXPECT_GT(session.thread()->consumed(), 500U);
  EXPECT_GT(session.params().optical_axis_rotation_rad, 0.005);
}

TEST(AdaptationThread, StoppedAdaptationKeepsTheLastParameters) {
  const AppConfig c = config("sim-paper");
  SimSession session(c, control::CalibrationParams{}, true, /*lockstep=*/true);
  (void)session.run_pass({});
  (void)session.run_pass({});
  const control::CalibrationParams adapted = session.params();
  EXPECT_GT(adapted.optical_axis_rotation_rad, 0.01);
  EXPECT_GT(adapted.version, 1U);
  session.thread()->stop();
  const RunSummary s = session.run_pass({});  // nothing consumes the records any more
  EXPECT_EQ(s.params.optical_axis_rotation_rad, adapted.optical_axis_rotation_rad);
  EXPECT_EQ(s.params.version, adapted.version);
  EXPECT_LT(s.mean_path_error_mm, 0.2);
}

}  // namespace
}  // namespace linetrack::firmware
