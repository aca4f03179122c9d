// Counts heap allocations made by the loop thread inside Cycle::step_rt (and the simulated
// drivers it calls) over 10^4 cycles. The global operator new is replaced in this test binary.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/rt/cycle.hpp"

namespace {
std::atomic<std::size_t> g_allocations{0};
thread_local bool g_counting = false;

void* counted_alloc(std::size_t n) {
  if (g_counting) {
    g_allocations.fetch_add(1, std::memory_order_relaxed);
  }
  if (void* p = std::malloc(n == 0 ? 1 : n)) {
    return p;
  }
  throw std::bad_alloc();
}
}  // namespace

void* operator new(std::size_t n) { return counted_alloc(n); }
void* operator new[](std::size_t n) { return counted_alloc(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return counted_alloc(n);
  } catch (...) {
    return nullptr;
  }
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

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
  g_counting = true;
  // An explicit call of the replaceable operator (a new-expression may be elided).
  void* probe = ::operator new(16);
  g_counting = false;
  ::operator delete(probe);
  ASSERT_EQ(g_allocations.load(), 1U);
  g_allocations = 0;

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
      g_counting = true;
      const CycleRecord rec = cycle.step_rt(k, params);
      g_counting = false;
      frames += rec.frame ? 1 : 0;
      cell.advance_rt();
    }
  }
  EXPECT_EQ(g_allocations.load(), 0U)
      << "heap allocations inside step_rt over " << cycles << " cycles";
  EXPECT_GT(frames, 9000U) << "the cycles must really have processed frames";
}

}  // namespace
}  // namespace linetrack::rt
