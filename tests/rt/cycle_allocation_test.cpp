// Counts heap allocations made by the loop thread inside Cycle::step_rt (and the simulated
// drivers it calls) over 10^4 cycles: every allocator the probe interposes (alloc_probe.hpp).
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "alloc_probe.hpp"
#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/drivers/tap.hpp"
#include "linetrack/drivers/trigger/sim_trigger.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/recording.hpp"
#include "linetrack/firmware/replay.hpp"
#include "linetrack/rt/cycle.hpp"

namespace linetrack::rt {
namespace {

TEST(CycleAllocation, NoHeapAllocationOver10000Cycles) {
  firmware::AppConfig c =
      firmware::load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  CycleSetup setup = c.cycle;
  setup.feedforward = firmware::load_feedforward(c);
  const control::JointVector q0 = firmware::start_joints(c);
  drivers::sim::SimCell cell(c.sim, q0);
  Cycle cycle(setup, CycleDrivers{cell.robot(), cell.camera()});
  const control::CalibrationParams params;

  // The counter must see allocations at all, or a zero below would prove nothing.
  linetrack_alloc_probe_count_this_thread(true);
  // An explicit call of the replaceable operator (a new-expression may be elided).
  void* probe = ::operator new(16);
  linetrack_alloc_probe_count_this_thread(false);
  ::operator delete(probe);
  ASSERT_EQ(linetrack_alloc_probe_counts().new_calls, 1U);
  linetrack_alloc_probe_reset();

  const auto per_run = static_cast<std::int64_t>(
      (cycle.reference().duration() + std::chrono::milliseconds(200)) / setup.period);
  std::size_t cycles = 0;
  std::size_t frames = 0;
  while (cycles < 10000) {
    cell.restart(q0);  // set-up between runs: not counted
    drivers::JointSample s;
    ASSERT_EQ(cell.robot().read_joints_rt(s), drivers::DriverStatus::kOk);
    control::JointVector q;
    for (std::size_t j = 0; j < 6; ++j) {
      q[static_cast<Eigen::Index>(j)] = s.position[j];
    }
    cycle.start_rt(q);
    for (std::int64_t k = 0; k < per_run && cycles < 10000; ++k, ++cycles) {
      linetrack_alloc_probe_count_this_thread(true);
      const CycleRecord rec = cycle.step_rt(k, params);
      linetrack_alloc_probe_count_this_thread(false);
      frames += rec.frame ? 1 : 0;
      cell.advance_rt();
    }
  }
  EXPECT_EQ(allocations(linetrack_alloc_probe_counts()), 0U)
      << "heap allocations inside step_rt over " << cycles << " cycles";
  EXPECT_GT(frames, 9000U) << "the cycles must really have processed frames";
}

// The cell's camera exposed by the simulated trigger (camera.triggered): the trigger's pulses,
// their strobe edges, the pairing and the cell's pending pulses, all taken in the loop.
TEST(CycleAllocation, TheTriggeredCameraAndItsTriggerDoNotAllocate) {
  firmware::AppConfig c = firmware::load_app_config(
      std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {"camera.triggered=true"});
  CycleSetup setup = c.cycle;
  setup.feedforward = firmware::load_feedforward(c);
  const control::JointVector q0 = firmware::start_joints(c);
  drivers::sim::SimCell cell(c.sim, q0);
  class CellClock final : public drivers::Clock {
   public:
    explicit CellClock(const drivers::sim::SimCell& cell) : cell_(cell) {}
    [[nodiscard]] std::chrono::nanoseconds now() const noexcept override {
      return cell_.cell_time();
    }

   private:
    const drivers::sim::SimCell& cell_;
  };
  CellClock clock(cell);
  drivers::SimTrigger trigger(c.trigger.sim, clock);
  cell.set_trigger(&trigger);
  Cycle cycle(setup, CycleDrivers{cell.robot(), cell.camera()});
  const control::CalibrationParams params;
  linetrack_alloc_probe_reset();
  std::size_t frames = 0;
  std::size_t cycles = 0;
  for (int run = 0; run < 4; ++run) {
    cell.restart(q0);  // set-up between runs: not counted
    trigger.start(drivers::CycleGrid{cell.epoch(), c.cycle.period, 0.0}, 1);
    cycle.start_rt(q0);
    for (std::int64_t k = 0; k < 150; ++k, ++cycles) {
      linetrack_alloc_probe_count_this_thread(true);
      const CycleRecord rec = cycle.step_rt(k, params);
      linetrack_alloc_probe_count_this_thread(false);
      frames += rec.frame ? 1 : 0;
      cell.advance_rt();
    }
  }
  EXPECT_EQ(allocations(linetrack_alloc_probe_counts()), 0U)
      << "heap allocations inside step_rt over " << cycles << " cycles";
  EXPECT_GT(frames, 500U) << "the triggered camera must really have delivered frames";
}

// The recording path on the loop side: the taps between the cycle and its drivers, the frame
// buffer claimed from the recorder and the hand-over of each cycle (the recorder thread, which
// allocates freely, is not counted: the counter is per thread).
TEST(CycleAllocation, RecordingAddsNoHeapAllocationOnTheLoopThread) {
  firmware::AppConfig c =
      firmware::load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  CycleSetup setup = c.cycle;
  setup.feedforward = firmware::load_feedforward(c);
  const control::JointVector q0 = firmware::start_joints(c);
  drivers::sim::SimCell cell(c.sim, q0);
  drivers::CycleIo io;
  drivers::RobotTap robot(cell.robot(), io);
  drivers::CameraTap camera(cell.camera(), io);
  Cycle cycle(setup, CycleDrivers{robot, camera});
  firmware::RecordingOptions ro;
  ro.file = std::string(::testing::TempDir()) + "/alloc.mcap";
  ro.config_file = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  ro.wait_for_space = false;  // the wall-clock mode: never waits
  auto recorder = std::make_unique<firmware::Recorder>(ro, c);
  auto pending = std::make_unique<firmware::RecordedCycle>();
  const control::CalibrationParams params;
  linetrack_alloc_probe_reset();
  drivers::JointSample s;
  ASSERT_EQ(cell.robot().read_joints_rt(s), drivers::DriverStatus::kOk);
  cycle.start_rt(q0);
  std::size_t pushed_frames = 0;
  for (std::int64_t k = 0; k < 140; ++k) {
    linetrack_alloc_probe_count_this_thread(true);
    io = drivers::CycleIo{};
    camera.set_frame_buffer_rt(recorder->claim_frame_rt(), false);
    const CycleRecord rec = cycle.step_rt(k, params);
    pending->tick = k;
    pending->io = io;
    pending->out = rec;
    pending->pixels = io.frame.status == drivers::DriverStatus::kOk && camera.frame_buffered();
    pushed_frames += pending->pixels ? 1 : 0;
    recorder->push_rt(*pending);
    linetrack_alloc_probe_count_this_thread(false);
    cell.advance_rt();
  }
  EXPECT_EQ(allocations(linetrack_alloc_probe_counts()), 0U)
      << "heap allocations on the loop side of the recording";
  // Frames went through (the rest was refused by the full ring and counted, never waited for).
  EXPECT_GT(pushed_frames, 10U);
  recorder->finish();
  EXPECT_GT(recorder->cycles_written(), 0U);
}

// Replay: the replay drivers fed from the decoded recording and the same cycle, every
// allocator counted in the replaying thread for each cycle's work (decoding the file before is
// set-up: it is not the loop).
TEST(CycleAllocation, ReplayDriversAndTheCycleDoNotAllocate) {
  linetrack_alloc_probe_reset();
  firmware::ReplayOptions o;
  o.check = true;
  o.cycle_hook = [](bool begin) { linetrack_alloc_probe_count_this_thread(begin); };
  const firmware::ReplaySummary s =
      firmware::replay(std::string(LINETRACK_SOURCE_DIR) + "/tests/data/sim-paper.mcap", o);
  EXPECT_GT(s.cycles, 100U);
  EXPECT_GT(s.frames, 100U);
  EXPECT_EQ(allocations(linetrack_alloc_probe_counts()), 0U) << "in " << s.cycles << " cycles";
  EXPECT_EQ(linetrack_alloc_probe_counts().free_calls, 0U);
}

}  // namespace
}  // namespace linetrack::rt
